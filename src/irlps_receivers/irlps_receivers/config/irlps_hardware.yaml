# IR-LPS hardware model: Table I of Martin-Gorostiza et al., "Coverage-mapping method based on a
# hardware model for mobile-robot positioning in intelligent spaces", IEEE TIM 59(2), 2010.
# Read and validated by irlps_receivers.hardware.load_hardware: an unknown key (typo), a wrong type
# or an impossible value (negative area, FOV >= 180 deg, s' >= f', ...) stops with an error naming
# the key. Units are in the key names. Values marked ASSUMPTION are not given by the paper.

# --- emitter: HIRL5012 IRED on the robot, pointing up ---
emitter_radiant_intensity_w_per_sr: 0.080   # P_emx, 80 mW/sr at I_DC = 100 mA
emitter_lambertian_order: 1.0               # n, generalized Lambertian pattern
modulation_frequency_hz: 4.0e+6              # f0 (VCXO, +-100 ppm)

# --- detector: NT54-520L PIN photodiode on the ceiling, pointing down ---
detector_responsivity_a_per_w: 0.55         # at 850 nm
spectral_matching_factor: 1.0               # rho(lambda) = responsivity x this (eq. 1)
detector_area_mm2: 5.1                      # A_s (AEPX65: 0.5)
detector_side_mm: null                      # L of the square detector; null = sqrt(A_s)
detector_capacitance_pf: 15.0               # C_D (AEPX65: 6)
detector_fov_half_angle_deg: 60.0           # FOV +-60 deg
detector_dark_current_a: 1.0e-9             # ASSUMPTION (shot noise only, negligible)
background_photocurrent_a: 0.0              # ambient-light dc photocurrent (shot noise)

# --- optical arrangement: detector out of focus behind a convergent lens (eq. 2) ---
lens_enabled: true
lens_focal_length_mm: 25.0                  # f' (nominal of Fig. 12: 30)
lens_detector_distance_mm: 15.0             # s' (nominal of Fig. 12: 20), must be < f'
lens_radius_mm: 30.0                        # R_l: ASSUMPTION, see docs/irlps.md

# --- i-v converter: OPA655P transimpedance stage (eq. 3-6) ---
opamp_voltage_noise_v_per_sqrt_hz: 6.0e-9   # V_n
opamp_current_noise_a_per_sqrt_hz: 1.3e-15  # I_n
opamp_open_loop_pole_hz: 2.4e+5              # intrinsic open-loop pole
opamp_open_loop_gain: 1000.0                # A_vo: ASSUMPTION = 240 MHz GBW / 240 kHz pole
opamp_input_capacitance_pf: 2.2             # C_in
feedback_resistance_ohm: 7100.0             # R_F
feedback_capacitance_pf: 4.7                # C_F
noninverting_resistance_ohm: 8200.0         # R_ni
noninverting_capacitance_nf: 1.0            # C_ni
temperature_k: 300.0                        # ASSUMPTION

# --- signal-treatment instrumentation stage ---
transimpedance_gain_v_per_a: 852.0e+3        # K01 * K_Z
stage2_gain: 0.97                           # K02
stage3_gain: 0.98                           # K03
intermediate_frequency_hz: 8000.0           # f_L (LO 32 kHz divided by 4, USSB)
demodulation_harmonics: 64                  # terms kept in the sums of eq. (8)-(10)
f4_cutoff_hz: 32.0                          # F4 (I and Q), first order, 3 dB
noise_bandwidth_hz: null                    # BW_N of eq. (10); null = (pi/2) x f4_cutoff_hz = 50.3 Hz
noise_folding_factor: 1.4142135623730951    # K_N3 = this x K01 K02 K03; ASSUMPTION sqrt(2), in [1, 2]
pll_loop_noise_bandwidth_hz: 1000.0         # ASSUMPTION; only matters below F4's 50 Hz BW_N
pll_input_bandwidth_hz: null                # B_in: read Fig. 8's SNR_PLL as the PLL input SNR over
                                            # B_in (loop SNR + 10 log10(B_in / min(B_L, BW_N)));
                                            # null = literal (SNR_PLL is the loop SNR); docs/irlps.md

# --- DPOA estimator hardware errors (eq. 14-15), Section V-A ---
gain_mismatch_delta_k: 0.001                # Delta K <= 0.1 %
phase_offset_i_deg: 0.1                     # phi_4^I
phase_offset_q_deg: 0.1                     # phi_4^Q
phase_offsets_calibrated: true              # common offset removed by calibration

# --- coverage (eq. 17-22) ---
snr_threshold_db: 65.0                      # SNR_eff_TH for 1 cm (0.048 deg) per the paper

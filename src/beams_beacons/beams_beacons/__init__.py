"""BeAMS On-Off-Keying code families, their validation, and the beacon node."""

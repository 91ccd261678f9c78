"""BeAMS rotating turret physics, the edge decoder, the turret sensor node and the Table II reproduction."""

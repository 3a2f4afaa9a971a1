"""Studies built on the simulation: the paper's theta_alpha sweep, the selection rule, the
sensitivity to calibrated parameters, the comparison with the paper's claims, and the report."""

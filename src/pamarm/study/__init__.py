"""Studies built on the simulation: the paper's theta_alpha sweep (:mod:`.section`), the selection
rule, the sensitivity to calibrated parameters, the comparison with the paper's claims and the
report; sweeps and Monte Carlo over any rig key (:mod:`.sweep`); the comparison of brake laws
(:mod:`.compare`) and robust tuning (:mod:`.tune`)."""

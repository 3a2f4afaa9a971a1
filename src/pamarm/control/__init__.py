"""Controllers: the pressure feed-forward and the brake laws. The built-in brake laws
(:mod:`pamarm.control.laws`) enter the registry (:mod:`pamarm.control.registry`) the first time it
is read, so importing the parameters does not load the compiler."""

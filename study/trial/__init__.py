"""Running one trial: the 1 kHz closed loop and the simulated robot."""

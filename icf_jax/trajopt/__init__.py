"""Trajectory optimisation baselines: STOMP and CHOMP (optax) on one shared cost."""

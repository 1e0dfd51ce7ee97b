"""Robosuite manipulation: Lift, Can and Square (the ``[robosuite]`` extra).

``tasks``, ``features`` and ``modes`` are plain NumPy and import without robosuite;
``sim`` (the simulator wrapper), ``scripted`` (demonstrators) and ``replay`` (perturbed
replays) need it and import it when first used.
"""

"""Meta-World tasks (the ``[metaworld]`` extra), demonstrated by Meta-World's own expert policies.

``tasks`` and ``modes`` are plain Python and import without Meta-World; ``sim`` (one
environment behind the names modeground uses) imports ``metaworld`` when first used.
Replays follow a demonstration's hand path with the perturbations robosuite's replays
use too (:mod:`modeground.manipulation.paths`: detours, impulses, gripper toggles).
"""

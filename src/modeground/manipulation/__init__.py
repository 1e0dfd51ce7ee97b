"""What arm domains share: end-effector paths and their perturbations (:mod:`.paths`), and the
grounding defaults and data layout of manipulation (:mod:`.grounding`)."""

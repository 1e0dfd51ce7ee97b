"""Mode-based policies on the 2D task: BC, GLiDE+BC, GLiDE+Planning; batched rollouts."""

"""The networks of Tang et al. 2022: the motion manifold and the transition sampler with their
dataclass configs (:mod:`.model`), and reading them from a checkpoint (:mod:`.checkpoints`).
Imports only the data layer."""

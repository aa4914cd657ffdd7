"""Motion data: rotation maths (:mod:`.rotations`), BVH files (:mod:`.bvh`), the skeleton and
forward kinematics (:mod:`.skeleton`), left-right mirroring (:mod:`.mirror`), the per-frame
features the networks read (:mod:`.features`), the data sets and their splits
(:mod:`.datasets`) and the synthetic set the tests use (:mod:`.synthetic`).
Imports only :mod:`motion_transition.conventions` and :mod:`motion_transition.util`."""

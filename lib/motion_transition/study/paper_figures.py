"""The paper's own figures on LaFAN1 (spec section 5, "Paper results on LaFAN1" and "Other
results"), as plain constants: read by the paper-tables notebook and by the README's headline
(:mod:`front_door`), which must not import the sweeps to get them."""

# The paper's benchmark lengths in Table 1 (5 / 15 / 30 frames); the study adds 45.
PAPER_LENGTHS = (5, 15, 30)

# Table 1 on LaFAN1 (spec section 5), at 5 / 15 / 30 frames.
PAPER_TABLE1 = {
    "ground_truth": {"foot_skate": (0.162, 0.141, 0.143)},
    "interp": {"L2P": (0.37, 1.24, 2.31), "NPSS": (0.0073, 0.1135, 0.5229), "foot_skate": (1.708, 2.081, 2.144)},
    "rtn": {"L2P": (0.22, 0.59, 1.16), "NPSS": (0.0056, 0.0719, 0.3495), "foot_skate": (0.483, 0.698, 0.930)},
    "rtn_skate": {"L2P": (0.28, 0.68, 1.27), "NPSS": (0.0071, 0.0799, 0.3715), "foot_skate": (0.249, 0.349, 0.455)},
    "ae": {"L2P": (0.28, 0.63, 1.16), "NPSS": (0.0078, 0.0835, 0.3721), "foot_skate": (0.294, 0.485, 0.649)},
    "no_hip": {"L2P": (0.20, 0.56, 1.11), "NPSS": (0.0055, 0.0701, 0.3420), "foot_skate": (0.255, 0.353, 0.502)},
    "paper": {"L2P": (0.20, 0.56, 1.12), "NPSS": (0.0055, 0.0702, 0.3455), "foot_skate": (0.244, 0.343, 0.469)},
    # Table 2 and the rotation-based lower body of Table 1 ("Other results").
    "full_body": {"L2P": (0.259, 0.612, 1.143)},
    "rotation_legs": {"foot_skate": (0.934, 1.035, 1.161)},
}
# Table 1 gives the position-based lower body of that comparison as 0.356 / 0.373 / 0.401 (a
# setting other than the headline row's): the rotation row is read against it.
PAPER_POSITION_LEGS_FOOT_SKATE = (0.356, 0.373, 0.401)

# Table 7: foot skate when the 30-frame transition is asked for in 8 frames (4x), 15 (2x),
# 60 (0.5x) and slowed down 100x (0.01x).
PAPER_TABLE7 = {"interp": (7.302, 3.917, 1.075, 0.004), "rtn": (4.050, 2.087, 0.814, 0.522),
                "paper": (3.363, 1.350, 0.438, 0.110)}
TABLE7_LENGTHS = (8, 15, 60)   # the changed-duration figures the sweep measures (0.01x: notebook 03)

"""Left-right mirroring of motion: a second, equally plausible training clip for every clip.

The mirror image of a motion swaps the left and right joints and reflects the world across
its vertical ``YZ`` plane (``M_W``: ``x -> -x``; conventions: Y up), so that every joint's
position becomes ``p'_j = M_W p_pair(j)``. Joint frames need not be mirror images of each
other in a BVH file (Bandai-Namco-2's right limbs point along -X where the left ones point
along +X, its hips are lateral along Y and its chest along Z), so each joint ``j`` gets its own
reflection ``A_j`` with ``A_j o_c = o_pair(c)`` for its children's offsets ``o_c``; then

    G'_j = M_W G_pair(j) A_j,    R'_j = A_parent(j) R_pair(j) A_j,

for global rotations ``G`` and local ``R``. ``A_j`` is chosen among ``-I``, the three axis
reflections and the root's lateral reflection, as the one that maps the children's offsets
best; ties and leaves (no children: no constraint) keep the parent's, then the first listed. With ``B = -A`` (a proper
rotation, a half turn or the identity) the rule in quaternions (w first) is

    q'_j = b_parent(j)* ⊗ q_pair(j) ⊗ b_j,    q'_0 = w ⊗ q_0 ⊗ b_0,

with ``w`` the half turn ``-M_W``. Mirroring twice gives back the motion (to float rounding;
a joint's quaternion may come back negated, the same rotation);
a skeleton whose offsets are not left-right symmetric is mirrored as well as its offsets allow,
:func:`symmetry_error` says how well.
"""

import re

import numpy as np
import torch

from motion_transition.data import rotations as rot

WORLD_REFLECTION = np.diag([-1.0, 1.0, 1.0])
# (a pattern naming one side, the replacement naming the other), tried in order.
_SIDE_RULES = [(r"Left", "Right"), (r"Right", "Left"), (r"left", "right"), (r"right", "left"),
               (r"_L$", "_R"), (r"_R$", "_L"), (r"_l$", "_r"), (r"_r$", "_l"),
               (r"^L_", "R_"), (r"^R_", "L_"), (r"^l_", "r_"), (r"^r_", "l_"),
               (r"^L(?=[A-Z])", "R"), (r"^R(?=[A-Z])", "L")]


def mirror_pairs(names) -> list[int]:
    """For each joint, the index of its left-right partner (itself for a central joint).

    Sides are read from the names: ``Left``/``Right`` anywhere, ``_L``/``_R`` suffixes,
    ``L_``/``R_`` prefixes, or ``LThigh``/``RThigh``. A sided joint without a partner is an error.
    """
    names = list(names)
    index = {n: i for i, n in enumerate(names)}
    pairs = []
    for i, name in enumerate(names):
        partner = i
        for pattern, other_side in _SIDE_RULES:
            if re.search(pattern, name):
                other = re.sub(pattern, other_side, name, count=1)
                if other not in index:
                    raise ValueError(f"joint {name!r} names a side, but its partner {other!r} is not in the skeleton")
                partner = index[other]
                break
        pairs.append(partner)
    return pairs


def _children(parents):
    kids = [[] for _ in parents]
    for j, parent in enumerate(parents):
        if parent >= 0:
            kids[parent].append(j)
    return kids


def frame_reflections(offsets, parents, pairs, upper_legs, tolerance: float = 2.0) -> np.ndarray:
    """``A_j`` (J, 3, 3) for every joint (module docstring); an error when no candidate maps a
    joint's children onto their partners' offsets within ``tolerance`` cm."""
    offsets = np.asarray(offsets, dtype=np.float64)
    left, right = upper_legs
    normal = offsets[left] - offsets[right]
    normal /= np.linalg.norm(normal)
    lateral = np.eye(3) - 2.0 * np.outer(normal, normal)
    # -I before the axis reflections: where a joint's one child leaves the twist open, limbs whose
    # bones point the other way on the other side (Maya's "behaviour" mirroring) flip every axis.
    candidates = [-np.eye(3)] + [np.diag(d) for d in ([-1.0, 1, 1], [1, -1.0, 1], [1, 1, -1.0])] + [lateral]
    kids = _children(parents)
    reflections = np.zeros((len(parents), 3, 3))
    for j in range(len(parents)):  # parents come before their children in a BVH hierarchy
        inherited = lateral if parents[j] < 0 else reflections[parents[j]]
        if not kids[j]:
            reflections[j] = inherited
            continue
        target = offsets[[pairs[c] for c in kids[j]]]
        source = offsets[kids[j]]

        def error(a):
            return float(np.abs(source @ a.T - target).max())

        best = min([inherited] + candidates, key=error)  # min keeps the first of equals: the parent's
        if error(best) > tolerance:
            raise ValueError(f"cannot mirror joint {j}: no reflection maps its children's offsets onto their "
                             f"partners' within {tolerance} cm (best {error(best):.2f} cm)")
        reflections[j] = best
    return reflections


def symmetry_error(skeleton) -> float:
    """Largest ``|A_j o_c - o_pair(c)|`` over the joints and their children (cm): 0 when the
    skeleton's offsets are exactly left-right symmetric."""
    offsets = np.asarray(skeleton.offsets, dtype=np.float64)
    pairs = mirror_pairs(skeleton.names)
    reflections = frame_reflections(offsets, skeleton.parents, pairs, skeleton.upper_legs)
    parents = np.asarray(skeleton.parents)
    errors = [np.abs(reflections[parents[c]] @ offsets[c] - offsets[pairs[c]]).max() for c in range(1, len(parents))]
    return float(max(errors))


def mirror_motion(local_quats, root_positions, skeleton):
    """The mirror image of a motion: local_quats (..., T, J, 4) w-first, root_positions
    (..., T, 3) cm -> the same shapes (NumPy in, NumPy out; torch in, torch out)."""
    as_numpy = isinstance(local_quats, np.ndarray)
    q = torch.as_tensor(local_quats, dtype=torch.float64)
    p = torch.as_tensor(root_positions, dtype=torch.float64)
    pairs = mirror_pairs(skeleton.names)
    parents = np.asarray(skeleton.parents)
    reflections = frame_reflections(skeleton.offsets, parents, pairs, skeleton.upper_legs)
    b = rot.matrix_to_quat(torch.as_tensor(-reflections))                          # (J, 4)
    b_parent = b[np.maximum(parents, 0)]
    b_parent[0] = rot.matrix_to_quat(torch.as_tensor(-WORLD_REFLECTION))
    b_parent = b_parent * torch.tensor([1.0, -1.0, -1.0, -1.0], dtype=b.dtype)   # conjugates
    b_parent[0, 1:] *= -1.0                                                         # the root's w is not conjugated
    swapped = q[..., pairs, :]
    mirrored = rot.quat_mul(rot.quat_mul(b_parent.expand_as(swapped), swapped), b.expand_as(swapped))
    positions = p @ torch.as_tensor(WORLD_REFLECTION).T
    mirrored, positions = mirrored.to(torch.float32), positions.to(torch.float32)
    if as_numpy:
        return mirrored.numpy(), positions.numpy()
    return mirrored, positions

"""Rotation maths: quaternions (w-first), matrices, Euler angles of any order, 6-D rotations.

Every function broadcasts over leading dimensions and accepts either torch tensors or NumPy
arrays; NumPy in gives NumPy out (computed through torch, so both paths share one
implementation). Conventions are those of :mod:`motion_transition.conventions`.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import torch

_AXES = {"X": 0, "Y": 1, "Z": 2}


def _numpy_compatible(fn):
    """Let ``fn`` (written for torch) take and return NumPy arrays as well."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        if not any(isinstance(a, np.ndarray) for a in args):
            return fn(*args, **kwargs)
        dtype = next(a.dtype for a in args if isinstance(a, np.ndarray))
        args = [torch.from_numpy(a if a.flags.c_contiguous else np.ascontiguousarray(a)) if isinstance(a, np.ndarray) else a
                for a in args]
        out = fn(*args, **kwargs)
        if isinstance(out, tuple):
            return tuple(o.numpy().astype(dtype, copy=False) for o in out)
        return out.numpy().astype(dtype, copy=False)

    return wrapper


# --- quaternions -----------------------------------------------------------------------------


@_numpy_compatible
def quat_normalize(q, eps: float = 1e-12):
    """``(..., 4) -> (..., 4)`` unit quaternions."""
    return q / torch.linalg.norm(q, dim=-1, keepdim=True).clamp_min(eps)


@_numpy_compatible
def quat_conjugate(q):
    """``(..., 4)``: the inverse of a unit quaternion."""
    return q * q.new_tensor([1.0, -1.0, -1.0, -1.0])


@_numpy_compatible
def quat_mul(a, b):
    """Hamilton product ``a * b`` of ``(..., 4)`` quaternions: ``b`` applied first, then ``a``."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        dim=-1,
    )


@_numpy_compatible
def quat_rotate(q, v):
    """Rotate vectors ``v (..., 3)`` by unit quaternions ``q (..., 4)``."""
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * torch.cross(u, v, dim=-1)
    return v + w * t + torch.cross(u, t, dim=-1)


@_numpy_compatible
def quat_fix_sign(q, dim: int = 0):
    """Remove sign flips along ``dim`` (time) so consecutive quaternions have a positive dot.

    ``q`` and ``-q`` are the same rotation; interpolation and the L2Q metric need the
    representative closest to the previous frame.
    """
    q = q.movedim(dim, 0)
    dots = (q[1:] * q[:-1]).sum(-1, keepdim=True)
    flips = torch.where(dots < 0, -1.0, 1.0).to(q.dtype)
    # The first frame keeps its sign (taken from q, so that a one-frame clip stays one frame).
    signs = torch.cat((torch.ones_like(q[:1, ..., :1]), torch.cumprod(flips, dim=0)), dim=0)
    return (q * signs).movedim(0, dim)


@_numpy_compatible
def quat_slerp(q0, q1, t):
    """Spherical linear interpolation between unit quaternions along the shorter arc.

    ``q0, q1 (..., 4)``; ``t`` broadcastable to ``(...,)``; ``t = 0`` gives ``q0``.
    """
    t = torch.as_tensor(t, dtype=q0.dtype)[..., None]
    dot = (q0 * q1).sum(-1, keepdim=True)
    q1 = torch.where(dot < 0, -q1, q1)
    dot = dot.abs().clamp(max=1.0)
    theta = torch.acos(dot)
    sin_theta = torch.sin(theta)
    near = sin_theta < 1e-6
    safe = torch.where(near, torch.ones_like(sin_theta), sin_theta)
    w0 = torch.where(near, 1.0 - t, torch.sin((1.0 - t) * theta) / safe)
    w1 = torch.where(near, t, torch.sin(t * theta) / safe)
    return quat_normalize(w0 * q0 + w1 * q1)


@_numpy_compatible
def quat_to_matrix(q):
    """``(..., 4)`` unit quaternions to ``(..., 3, 3)`` matrices."""
    w, x, y, z = quat_normalize(q).unbind(-1)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    rows = (
        1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
        2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
        2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
    )
    return torch.stack(rows, dim=-1).reshape(q.shape[:-1] + (3, 3))


@_numpy_compatible
def matrix_to_quat(m):
    """``(..., 3, 3)`` rotation matrices to ``(..., 4)`` unit quaternions with ``w >= 0``.

    Builds the four candidate solutions and keeps, per element, the one computed from the
    largest diagonal term, which avoids dividing by a small number.
    """
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    trace_terms = torch.stack(
        (1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22), dim=-1
    )
    candidates = torch.stack(
        (
            torch.stack((trace_terms[..., 0], m21 - m12, m02 - m20, m10 - m01), -1),
            torch.stack((m21 - m12, trace_terms[..., 1], m01 + m10, m02 + m20), -1),
            torch.stack((m02 - m20, m01 + m10, trace_terms[..., 2], m12 + m21), -1),
            torch.stack((m10 - m01, m02 + m20, m12 + m21, trace_terms[..., 3]), -1),
        ),
        dim=-2,
    )
    best = trace_terms.argmax(-1)
    q = torch.gather(candidates, -2, best[..., None, None].expand(best.shape + (1, 4))).squeeze(-2)
    q = quat_normalize(q)
    return torch.where(q[..., :1] < 0, -q, q)


@_numpy_compatible
def quat_between(u, v):
    """The shortest-arc unit quaternion rotating direction ``u (..., 3)`` onto ``v (..., 3)``."""
    u = u / torch.linalg.norm(u, dim=-1, keepdim=True)
    v = v / torch.linalg.norm(v, dim=-1, keepdim=True)
    w = 1.0 + (u * v).sum(-1, keepdim=True)
    axis = torch.cross(u, v, dim=-1)
    # Opposite directions: any axis perpendicular to u serves for the half turn.
    helper = torch.where(u[..., :1].abs() < 0.9, u.new_tensor([1.0, 0.0, 0.0]), u.new_tensor([0.0, 1.0, 0.0]))
    perpendicular = torch.cross(u, helper.expand_as(u), dim=-1)
    opposite = w < 1e-7
    axis = torch.where(opposite, perpendicular, axis)
    w = torch.where(opposite, torch.zeros_like(w), w)
    return quat_normalize(torch.cat((w, axis), dim=-1))


# --- Euler angles ----------------------------------------------------------------------------


def _axis_matrix(axis: int, angle):
    c, s = torch.cos(angle), torch.sin(angle)
    one, zero = torch.ones_like(angle), torch.zeros_like(angle)
    if axis == 0:
        rows = (one, zero, zero, zero, c, -s, zero, s, c)
    elif axis == 1:
        rows = (c, zero, s, zero, one, zero, -s, zero, c)
    else:
        rows = (c, -s, zero, s, c, zero, zero, zero, one)
    return torch.stack(rows, dim=-1).reshape(angle.shape + (3, 3))


def _parse_order(order: str) -> tuple[int, int, int]:
    order = order.upper()
    if len(order) != 3 or set(order) != {"X", "Y", "Z"}:
        raise ValueError(f"Euler order must be a permutation of 'XYZ', got {order!r}")
    return tuple(_AXES[a] for a in order)


@_numpy_compatible
def euler_to_matrix(angles, order: str):
    """Euler angles ``(..., 3)`` in radians, in the order written (``"ZYX"`` means
    ``Rz(a0) @ Ry(a1) @ Rx(a2)``, the BVH convention), to ``(..., 3, 3)`` matrices."""
    axes = _parse_order(order)
    m = _axis_matrix(axes[0], angles[..., 0])
    m = m @ _axis_matrix(axes[1], angles[..., 1])
    return m @ _axis_matrix(axes[2], angles[..., 2])


@_numpy_compatible
def matrix_to_euler(m, order: str):
    """Inverse of :func:`euler_to_matrix`; the middle angle lies in ``[-pi/2, pi/2]``."""
    i, j, k = _parse_order(order)
    parity = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    middle = torch.asin((parity * m[..., i, k]).clamp(-1.0, 1.0))
    first = torch.atan2(-parity * m[..., j, k], m[..., k, k])
    last = torch.atan2(-parity * m[..., i, j], m[..., i, i])
    return torch.stack((first, middle, last), dim=-1)


def euler_to_quat(angles, order: str):
    """Euler angles ``(..., 3)`` (radians, written order) to w-first quaternions."""
    return matrix_to_quat(euler_to_matrix(angles, order))


def quat_to_euler(q, order: str):
    """W-first quaternions ``(..., 4)`` to Euler angles ``(..., 3)`` in the written order."""
    return matrix_to_euler(quat_to_matrix(q), order)


# --- 6-D rotations ---------------------------------------------------------------------------


@_numpy_compatible
def matrix_to_sixd(m):
    """``(..., 3, 3) -> (..., 6)``: the first two columns, concatenated."""
    return torch.cat((m[..., :, 0], m[..., :, 1]), dim=-1)


@_numpy_compatible
def sixd_to_matrix(r6, eps: float = 1e-8):
    """``(..., 6) -> (..., 3, 3)`` by Gram-Schmidt; works for any (non-degenerate) 6-vector,
    so a sum ``r + ṙ`` that left the manifold is projected back onto it."""
    a, b = r6[..., :3], r6[..., 3:]
    x = a / torch.linalg.norm(a, dim=-1, keepdim=True).clamp_min(eps)
    b = b - (x * b).sum(-1, keepdim=True) * x
    y = b / torch.linalg.norm(b, dim=-1, keepdim=True).clamp_min(eps)
    z = torch.cross(x, y, dim=-1)
    return torch.stack((x, y, z), dim=-1)


def quat_to_sixd(q):
    return matrix_to_sixd(quat_to_matrix(q))


def sixd_to_quat(r6):
    return matrix_to_quat(sixd_to_matrix(r6))


# --- rotations about the up axis -------------------------------------------------------------


@_numpy_compatible
def yaw_matrix(angle):
    """Rotation about +Y by ``angle (...)`` radians: ``(..., 3, 3)``; maps +Z towards +X."""
    return _axis_matrix(1, angle)


@_numpy_compatible
def yaw_of_direction(direction):
    """Heading ``(...)`` of a direction ``(..., 3)``: the angle from +Z towards +X of its
    horizontal part."""
    return torch.atan2(direction[..., 0], direction[..., 2])


def degrees(x):
    return x * (180.0 / math.pi)


def radians(x):
    return x * (math.pi / 180.0)

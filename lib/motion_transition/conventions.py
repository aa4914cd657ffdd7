"""The one glossary of conventions that every module of the study follows.

Read this before touching any maths. Every function in the package obeys it; where a
function deviates (the LaFAN1 benchmark's own facing rule, for instance) its docstring says so.

Units and axes
--------------
* Lengths are **centimetres** (LaFAN1 and Bandai-Namco-2 are both authored in cm).
* Time is counted in **frames** at ``FPS = 30``; a velocity is a displacement per frame
  (cm/frame) unless a name ends in ``_per_s``.
* The world is **right-handed, Y up** (``UP_AXIS = 1``); the ground is the plane ``y = 0``.
* Angles are radians inside the library; BVH files store degrees and are converted on read.

Rotations
---------
* Quaternions are **w-first** ``(w, x, y, z)``, unit length, arrays of shape ``(..., 4)``.
  ``q`` rotates a vector ``v`` as ``q v q*``. Composition ``quat_mul(a, b)`` applies ``b``
  first, then ``a`` (same order as matrices).
* Rotation matrices have shape ``(..., 3, 3)`` and act on **column vectors**: ``v' = R @ v``.
* Euler angles follow BVH: the channel list ``Zrotation Yrotation Xrotation`` is the order
  string ``"ZYX"`` and means ``R = Rz(a) @ Ry(b) @ Rx(c)`` (intrinsic rotations in the
  written order; scipy's ``Rotation.from_euler("ZYX", ...)`` with upper-case letters).
* The **6-D rotation** (Zhang et al. 2018, "two-axis" form) is the first two *columns* of the
  matrix, concatenated: ``r6 = [R[:, 0], R[:, 1]]``, shape ``(..., 6)``. Back to a matrix by
  Gram-Schmidt. An angular velocity ``ṙ`` is the plain difference of two 6-D vectors.

Skeletons and kinematics
------------------------
* Joints are stored in an order where every parent precedes its children; ``parents[0] = -1``
  and joint 0 is the **hip** (root). Local rotations are parent-relative;
  ``global_R[j] = global_R[parent] @ local_R[j]`` and
  ``global_p[j] = global_R[parent] @ offset[j] + global_p[parent]``.
* Joint groups (spec section 1): ``hip`` = joint 0; ``lower`` (``L``) = the 8 leg joints in
  the order (left upper leg, left lower leg, left foot, left toe, right upper leg, right lower
  leg, right foot, right toe); ``upper`` (``U``) = every other joint. The lower body is
  *position based*: ``p_L`` and ``v_L`` hold the 6 joints below the upper legs (knees,
  feet, toes), which are ``lower[2:] `` of each side.

Character frame (spec section 1, an **[open]** choice made here)
----------------------------------------------------------------
* The character frame of frame ``i`` has its origin at the hip projected on the ground and is
  rotated about Y by the facing angle ``ψ_i``: ``+Z`` of the character frame is where the
  character faces. ``ψ`` is measured from world ``+Z`` towards ``+X``.
* Facing comes from the hip: the horizontal direction perpendicular to the line between the
  two upper-leg joints (``cross(left - right, up)``), which depends on the hip rotation only.
* Network inputs at frame ``i`` are expressed in the axes of frame ``i``'s character frame.
  Velocities are one-frame displacements; the velocity that *produces* frame ``i + 1`` is
  expressed in frame ``i``'s axes, so a step can be integrated without knowing ``ψ_{i+1}``.
* ``p_L`` is hip-relative (joint position minus hip position), so that the velocity of a
  foot over the ground is ``v_L + v_h`` (the paper's foot loss).

Foot contacts and skating
-------------------------
* A foot joint (foot or toe) is in contact at frame ``i`` when its speed
  ``|x_i - x_{i-1}|`` is below ``CONTACT_SPEED_CM_PER_FRAME``. The paper prints 0.2 cm/s,
  which no motion-capture foot attains (noise alone exceeds it); the LaFAN1 reference uses a
  squared-velocity factor of 0.02 (about 0.14 cm/frame). We use 1.0 cm/frame (30 cm/s),
  measured on Bandai-Namco-2 to separate planted from swinging feet; it is a parameter.
* Foot skate (paper Eq. 15): ``v_f * clamp(2 - 2 h / H, 0, 1)`` with ``H = 2.5`` cm, ``v_f``
  the horizontal speed of a toe joint in **cm/frame** and ``h`` its height above the ground.
"""

FPS = 30
UP_AXIS = 1
LENGTH_UNIT = "cm"
QUATERNION_ORDER = "wxyz"

CONTACT_SPEED_CM_PER_FRAME = 1.0
FOOT_SKATE_HEIGHT_CM = 2.5

# Context frames given by the LaFAN1 benchmark (frames 0..9; frame 9 is the last context frame).
BENCHMARK_CONTEXT_FRAMES = 10
BENCHMARK_LENGTHS = (5, 15, 30, 45)

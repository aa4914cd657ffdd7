"""RTN (``SamplerConfig.next_frame = "direct"``), the paper's Table 1 baseline: its decoder's
outputs are the next frame itself, and its leg positions are forward kinematics of its
rotations, checked against an analytic chain."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from motion_transition.data.skeleton import Skeleton
from motion_transition.data.synthetic_body import synthetic_skeleton as synthetic_body
from motion_transition.models.model import (CharacterState, ManifoldConfig, MotionManifold, SamplerConfig,
                                            TransitionSampler)

TOY_MANIFOLD = ManifoldConfig(latent_size=4, hidden_size=16, experts=2, gate_hidden=8)


def synthetic_skeleton() -> Skeleton:
    names, parents, offsets = synthetic_body()
    return Skeleton(names=list(names), parents=np.asarray(parents), offsets=np.asarray(offsets), lower=[])


def _rtn(skeleton, next_frame="direct"):
    cfg = SamplerConfig(encoder_hidden=16, encoding_size=8, lstm_size=16, decoder_hidden=(16, 8),
                        time_embedding_size=8, next_frame=next_frame)
    return TransitionSampler(skeleton, MotionManifold(skeleton, TOY_MANIFOLD), cfg).eval()


def _identity_state(skeleton, batch=1):
    J = skeleton.num_joints
    rot6 = torch.tensor([1.0, 0.0, 0.0, 0.0, 1.0, 0.0]).expand(batch, J, 6).clone()
    offsets = torch.as_tensor(skeleton.offsets, dtype=torch.float32)
    positions = torch.zeros(J, 3)
    for j in range(1, J):  # identity rotations: each joint sits at its parent plus its offset
        positions[j] = positions[skeleton.parents[j]] + offsets[j]
    lower = positions[skeleton.lower_positional].expand(batch, -1, -1).clone()
    return CharacterState(torch.zeros(batch, 3), torch.eye(3).expand(batch, 3, 3).clone(), rot6, lower,
                          torch.zeros(batch, 3), torch.zeros_like(lower))


def test_rtn_decodes_no_latent_and_predicts_every_joint_s_rotation_change():
    sk = synthetic_skeleton()
    rtn = _rtn(sk)
    method = TransitionSampler(sk, MotionManifold(sk, TOY_MANIFOLD),
                               SamplerConfig(encoder_hidden=16, encoding_size=8, lstm_size=16, decoder_hidden=(16, 8),
                                             time_embedding_size=8))
    # The method: z (4) + hip velocity (3) + upper (6 |U|) + hip rotation (6); RTN: no z, legs (6 x 8) added.
    n_u, n_l = len(sk.upper), len(sk.lower)
    assert method.head.out_features == 4 + 3 + 6 * n_u + 6
    assert rtn.head.out_features == 3 + 6 * n_u + 6 + 6 * n_l
    with pytest.raises(ValueError, match="next_frame"):
        _rtn(sk, next_frame="both")


def test_rtn_legs_are_forward_kinematics_of_its_rotations():
    """A head that outputs a fixed frame (zero weights, its bias the frame): a hip step of 2 cm
    along x, no rotation change but a left knee bent 90 degrees about x; the leg positions must
    then be the analytic chain with the lower leg's offset turned."""
    sk = synthetic_skeleton()
    rtn = _rtn(sk)
    n_u = len(sk.upper)
    frame = torch.zeros(rtn.head.out_features)
    frame[0] = 2.0  # hip velocity x, in the character axes (heading 0: the world's)
    knee = sk.lower[1]  # the left lower leg, whose rotation moves the foot and toe
    knee_slot = sk.lower.index(knee)
    # 90 degrees about x: columns (1, 0, 0) and (0, 0, 1); the identity's are (1, 0, 0), (0, 1, 0).
    change = torch.tensor([0.0, 0.0, 0.0, 0.0, -1.0, 1.0])
    frame[3 + 6 * n_u + 6 + 6 * knee_slot: 3 + 6 * n_u + 6 + 6 * (knee_slot + 1)] = change
    with torch.no_grad():
        rtn.head.weight.zero_()
        rtn.head.bias.copy_(frame)
    state = _identity_state(sk)
    target = _identity_state(sk)
    with torch.no_grad():
        nxt, _, z = rtn.step(state, target, torch.tensor([10.0]), rtn.initial_hidden(1))
    assert z is None
    assert torch.allclose(nxt.hip_position, torch.tensor([[2.0, 0.0, 0.0]]), atol=1e-5)
    # By hand: the foot is the knee plus R_x(90°) applied to the foot's offset.
    offsets = torch.as_tensor(sk.offsets, dtype=torch.float32)
    rotation = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    world_rotation, position = {0: torch.eye(3)}, {0: torch.zeros(3)}
    for j in range(1, sk.num_joints):  # parents come before their children
        parent = sk.parents[j]
        position[j] = position[parent] + world_rotation[parent] @ offsets[j]
        world_rotation[j] = world_rotation[parent] @ (rotation if j == knee else torch.eye(3))
    expected = torch.stack([position[j] for j in sk.lower_positional])
    assert torch.allclose(nxt.lower_positions[0], expected, atol=1e-4)
    # And the leg velocity is the displacement from the state before.
    assert torch.allclose(nxt.lower_velocity, nxt.lower_positions - state.lower_positions)
    foot = sk.lower[2]
    assert not math.isclose(float(nxt.lower_positions[0, sk.lower_positional.index(foot), 1]),
                            float(state.lower_positions[0, sk.lower_positional.index(foot), 1]), abs_tol=1e-3)


def test_the_fast_steppers_refuse_rtn_in_one_line():
    from motion_transition.inference.realtime import CompactStepper
    from motion_transition.inference.stepper import FastStepper

    rtn = _rtn(synthetic_skeleton())
    for stepper in (FastStepper, CompactStepper):
        with pytest.raises(ValueError, match="RTN"):
            stepper(rtn)
    assert np.isfinite(rtn.head.weight.detach().numpy()).all()

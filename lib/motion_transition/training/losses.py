"""The loss terms that are not plain differences (spec sections 2 and 3): bone lengths, foot
contact, KL per latent dimension with free bits; and stacking a rollout's states so that each
term is computed once over all its frames."""

from __future__ import annotations

import dataclasses

import torch

from motion_transition.data.skeleton import Skeleton
from motion_transition.models.model import CharacterState


def bone_loss(pred: CharacterState, true_hip_rotation, skeleton: Skeleton):
    """``| |p_j - p_k| - bone length |`` over the leg bones (upper leg -> knee -> foot -> toe)."""
    lower = skeleton.lower
    offsets = torch.as_tensor(skeleton.offsets, dtype=pred.lower_positions.dtype, device=pred.lower_positions.device)
    up_legs = (true_hip_rotation[:, None] @ offsets[[lower[0], lower[4]], :, None])[..., 0]    # (B, 2, 3)
    p = pred.lower_positions
    chains = [(up_legs[:, 0], p[:, 0]), (p[:, 0], p[:, 1]), (p[:, 1], p[:, 2]),
              (up_legs[:, 1], p[:, 3]), (p[:, 3], p[:, 4]), (p[:, 4], p[:, 5])]
    lengths = torch.linalg.norm(offsets[[lower[1], lower[2], lower[3], lower[5], lower[6], lower[7]]], dim=-1)
    err = [torch.abs(torch.linalg.norm(a - b, dim=-1) - lengths[k]) for k, (a, b) in enumerate(chains)]
    return torch.stack(err, -1).mean()


FEET_IN_LOWER_POSITIONS = [1, 2, 4, 5]  # foot, toe of each side inside lower_positional


def foot_loss(pred: CharacterState, contacts, contact_count=None):
    """Mean ground speed ``|v_L + v_h|`` of the feet that the ground truth has in contact.

    ``contact_count`` replaces ``contacts.sum()`` as the divisor: a data-parallel rank passes
    the whole batch's count over the number of ranks, so the ranks' mean is the batch's mean.
    """
    count = contacts.sum() if contact_count is None else contact_count
    return (foot_ground_speed(pred) * contacts).sum() / count.clamp_min(1.0)


def foot_ground_speed(pred: CharacterState):
    """Ground speed ``|v_L + v_h|`` (B, 4) of the foot and toe joints of a state (cm/frame)."""
    return torch.linalg.norm(pred.lower_velocity[:, FEET_IN_LOWER_POSITIONS] + pred.hip_velocity[:, None], dim=-1)


def stack_states(states) -> CharacterState:
    """Frames of a rollout, a list of S states of B characters, as one state of S*B (frames first)."""
    return CharacterState(*(torch.cat([getattr(s, f.name) for s in states]) for f in dataclasses.fields(CharacterState)))


def kl_per_dimension(mu, logvar):
    """KL(q(z|x) || N(0, I)) of each latent dimension, averaged over the batch: (..., B, L) -> (L,)."""
    return (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp())).flatten(0, -2).mean(0)


def kl_loss(mu, logvar, normalisation: str = "untrained", free_bits: float = 0.0):
    """The KL term: summed over the latent dimensions (``"untrained"``, the paper's form, whose
    scale the trainer then divides by), or averaged over them (``"per_dimension"``, nats per
    dimension). With ``free_bits`` each dimension's batch-mean KL counts as at least that much,
    so its gradient is zero below it."""
    per_dim = kl_per_dimension(mu, logvar)
    if free_bits > 0:
        per_dim = per_dim.clamp_min(free_bits)
    if normalisation == "per_dimension":
        return per_dim.mean()
    if normalisation == "untrained":
        return per_dim.sum()
    raise ValueError(f"kl_normalisation must be 'per_dimension' or 'untrained', not {normalisation!r}")



"""Data-parallel training: two gloo ranks started by torchrun on the CPU train the weights that
one process trains on the combined batch (the ranks draw the same global batch and keep their
rows, and the foot loss divides by the whole batch's contact count)."""

import json
import os
import subprocess
import sys

import torch

from motion_transition.data.datasets import load_motion_data
from motion_transition.data.synthetic import generate_synthetic
from motion_transition.models.checkpoints import load_manifold
from motion_transition.training.config import TrainConfig
from motion_transition.training.trainer import Trainer

TOY_MANIFOLD = dict(latent_size=4, hidden_size=16, experts=2, gate_hidden=8)
STEPS = 4


def config(run_dir, data_path):
    # Scheduled sampling and stage 2 (foot and bone losses) both happen within the 4 steps.
    return dict(kind="manifold", dataset="synthetic", data_path=str(data_path), run_dir=str(run_dir), seed=1,
                batch_size=8, stage1_iterations=2, stage2_iterations=STEPS - 2, ss_epochs=0.05, warmup_epochs=0.05,
                lr=1e-3, lr_final=1e-4, checkpoint_every=2, log_every=1, threads=1, progress=False,
                model=TOY_MANIFOLD, device="cpu", precision="float32")


def test_two_gloo_ranks_train_what_one_process_trains_on_the_whole_batch(tmp_path):
    source = tmp_path / "set"
    generate_synthetic(source, clips_per_subject=1, frames_per_clip=200)
    # The ranks load the set as a training run does, through the default cache folder.
    dataset = load_motion_data("synthetic", source)
    Trainer(TrainConfig(**config(tmp_path / "single", source)), dataset).run()

    run_config = tmp_path / "ddp.json"
    run_config.write_text(json.dumps(config(tmp_path / "ddp", source)))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    result = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
                             "-m", "motion_transition.train", "--config", str(run_config)],
                            capture_output=True, text=True, env=env, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert json.loads(result.stdout.strip().splitlines()[-1])["step"] == STEPS

    a, b = load_manifold(tmp_path / "single" / "checkpoint.pt"), load_manifold(tmp_path / "ddp" / "checkpoint.pt")
    for (name, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items()):
        assert torch.allclose(x, y, rtol=1e-4, atol=1e-6), f"{name} differs by {float((x - y).abs().max()):.3g}"
    # The run moved away from its initial weights, so the comparison is not between two untrained models.
    fresh = Trainer(TrainConfig(**config(tmp_path / "fresh", source)), dataset).model
    assert any(not torch.allclose(x, y) for x, y in zip(fresh.state_dict().values(), a.state_dict().values()))

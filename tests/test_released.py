"""Which released sampler a command uses when none is named: the real-time pair where it is
released, the paper-size reproduction where it is not, and one line naming both places where
neither is."""

import pytest

from motion_transition.inference.cli import main as transition_main
from motion_transition.inference.released import REALTIME, REPRODUCTION, default_sampler


def _release(root, template, dataset="bandai-namco-2"):
    path = root / template.format(dataset=dataset)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"weights")
    return path


def test_the_real_time_pair_is_the_default_where_it_is_released(tmp_path):
    reproduction = _release(tmp_path, REPRODUCTION)
    assert default_sampler(root=tmp_path) == reproduction
    realtime = _release(tmp_path, REALTIME)
    assert realtime.parent.name == "realtime" and default_sampler(root=tmp_path) == realtime
    with pytest.raises(FileNotFoundError, match="lafan1/realtime/sampler.pt.*lafan1/sampler.pt"):
        default_sampler("lafan1", root=tmp_path)


def test_the_generator_without_a_checkpoint_says_which_it_looked_for(tmp_path, monkeypatch, capsys):
    import motion_transition.inference.cli as cli

    monkeypatch.setattr(cli, "default_sampler", lambda: default_sampler(root=tmp_path))
    code = transition_main(["--context", str(tmp_path / "a.bvh"), "--target", str(tmp_path / "b.bvh"),
                            "--frames", "30", "--out", str(tmp_path / "out.bvh")])
    assert code != 0
    err = capsys.readouterr().err
    assert "--checkpoint not given" in err and "realtime/sampler.pt" in err
    assert not (tmp_path / "out.bvh").exists()

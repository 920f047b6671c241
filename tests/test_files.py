"""morphik's one cache directory and its one atomic write (morphik._files)."""
import os

import numpy as np
import pytest

from morphik._files import atomic_torch_save, atomic_write, atomic_write_text, cache_dir


def test_cache_dir_env_and_default(monkeypatch, tmp_path):
    """$MORPHIK_CACHE_DIR wins (home expanded); without it, platformdirs' user cache dir for morphik."""
    import platformdirs

    monkeypatch.setenv("MORPHIK_CACHE_DIR", str(tmp_path / "c"))
    assert cache_dir() == tmp_path / "c" and cache_dir("finetuned", "x.pt") == tmp_path / "c" / "finetuned" / "x.pt"
    monkeypatch.setenv("MORPHIK_CACHE_DIR", "~/somewhere")
    assert str(cache_dir()) == os.path.expanduser("~/somewhere")
    monkeypatch.delenv("MORPHIK_CACHE_DIR")
    monkeypatch.setenv("MORPHIK_CACHE", str(tmp_path / "old"))  # the zoo's old variable means nothing now
    assert str(cache_dir()) == platformdirs.user_cache_dir("morphik")


def test_every_cache_user_shares_the_directory(monkeypatch, tmp_path):
    """The zoo, the robot catalogue and the fine-tune cache all live under the one cache directory."""
    from morphik.learn import finetune
    from morphik.robots import real as robots, zoo

    monkeypatch.setenv("MORPHIK_CACHE_DIR", str(tmp_path))
    assert os.path.dirname(zoo._class_path(6, 10, 0)) == str(tmp_path)
    assert robots.cache_dir() == tmp_path
    torch = pytest.importorskip("torch")
    from morphik.learn.model import ModelConfig, MorphIK

    torch.manual_seed(0)
    assert finetune.cache_path("abc", MorphIK(ModelConfig.tiny())).parent == tmp_path / "finetuned"


def test_atomic_write_replaces_and_cleans_up(tmp_path):
    """The file appears complete under its name; a failing writer leaves the old file and no temporary file."""
    path = tmp_path / "sub" / "a.txt"
    atomic_write_text(path, "one")
    assert path.read_text() == "one" and oct(path.stat().st_mode & 0o777) == "0o644"

    def broken(tmp):
        with open(tmp, "w") as fh:
            fh.write("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write(path, broken)
    assert path.read_text() == "one" and sorted(os.listdir(path.parent)) == ["a.txt"]


def test_atomic_write_keeps_the_suffix(tmp_path):
    """Writers that append a suffix (np.savez adds .npz) still land on the target name."""
    path = tmp_path / "z.npz"
    atomic_write(path, lambda tmp: np.savez(tmp, a=np.arange(3)))
    assert np.array_equal(np.load(path)["a"], np.arange(3)) and os.listdir(tmp_path) == ["z.npz"]
    atomic_torch_save({"x": 1}, tmp_path / "t.pt")
    import torch

    assert torch.load(tmp_path / "t.pt") == {"x": 1}

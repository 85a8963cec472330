"""The zarr ReplayBuffer layout, read back with zarr alone (no vitac_hw in the reading path)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from vitac_hw.errors import UserError
from vitac_hw.policy.dataset import ReplayBufferWriter


def read_replay_buffer(path):
    """What a diffusion-policy-style loader does: plain zarr, data/<key> and meta/episode_ends."""
    import zarr

    root = zarr.open_group(str(path), mode="r")
    ends = root["meta"]["episode_ends"][:]
    data = {k: root["data"][k][:] for k in root["data"].array_keys()}
    return ends, data


PLAIN_READER = """
import json, sys
import numpy as np
import zarr
root = zarr.open_group(sys.argv[1], mode="r")
ends = root["meta"]["episode_ends"][:]
out = {"ends": ends.tolist(), "vitac_hw_loaded": any(m.startswith("vitac_hw") for m in sys.modules)}
for k in root["data"].array_keys():
    a = root["data"][k][:]
    out[k] = {"shape": list(a.shape), "dtype": str(a.dtype), "sum": float(np.float64(a).sum())}
print(json.dumps(out))
"""


def _episode(rng, n):
    return {"tactile": rng.random((n, 4, 16, 16)).astype(np.float32),
            "timestamp": 100.0 + np.arange(n) / 10.0,
            "joint_q": rng.normal(size=(n, 7)).astype(np.float32)}


def test_episodes_concatenate_and_reload_with_plain_zarr(tmp_path):
    rng = np.random.default_rng(0)
    episodes = [_episode(rng, n) for n in (37, 5, 300)]
    out = tmp_path / "set.zarr"
    with ReplayBufferWriter(out, attrs={"rate_hz": 10.0}) as w:
        for ep in episodes:
            w.add_episode(ep)
    ends, data = read_replay_buffer(out)
    assert ends.dtype == np.int64 and list(ends) == [37, 42, 342]
    starts = np.concatenate([[0], ends[:-1]])
    for ep, s, e in zip(episodes, starts, ends, strict=True):
        for key, arr in ep.items():
            assert np.array_equal(data[key][s:e], arr)
            assert data[key].dtype == arr.dtype
    fresh = subprocess.run([sys.executable, "-c", PLAIN_READER, str(out)], capture_output=True, text=True,
                           check=True, cwd=tmp_path)
    seen = json.loads(fresh.stdout)
    assert seen["ends"] == [37, 42, 342] and not seen["vitac_hw_loaded"]
    for key in episodes[0]:
        assert seen[key]["shape"][0] == 342
        assert seen[key]["sum"] == pytest.approx(sum(float(np.float64(ep[key]).sum()) for ep in episodes))
    zarray = json.loads((out / "data" / "tactile" / ".zarray").read_text())
    assert zarray["zarr_format"] == 2 and zarray["compressor"]["id"] == "blosc"
    assert json.loads((out / ".zattrs").read_text())["rate_hz"] == 10.0


def test_mismatched_episodes_are_refused_before_anything_is_written(tmp_path):
    rng = np.random.default_rng(1)
    w = ReplayBufferWriter(tmp_path / "a.zarr")
    w.add_episode(_episode(rng, 10))
    bad = _episode(rng, 4)
    bad["tactile"] = bad["tactile"][:, :2]
    with pytest.raises(UserError, match=r"data/tactile: episode has per-step shape \(2, 16, 16\)"):
        w.add_episode(bad)
    missing = _episode(rng, 4)
    del missing["joint_q"]
    with pytest.raises(UserError, match="differ from earlier episodes"):
        w.add_episode(missing)
    ragged = _episode(rng, 4)
    ragged["joint_q"] = ragged["joint_q"][:3]
    with pytest.raises(UserError, match="share a non-zero length"):
        w.add_episode(ragged)
    w.close()
    ends, data = read_replay_buffer(tmp_path / "a.zarr")
    assert list(ends) == [10] and all(len(a) == 10 for a in data.values())


def test_existing_output_needs_overwrite_and_only_a_zarr_store_is_replaced(tmp_path):
    w = ReplayBufferWriter(tmp_path / "b.zarr")
    w.add_episode(_episode(np.random.default_rng(2), 3))
    w.close()
    with pytest.raises(UserError, match="already exists; pass --overwrite"):
        ReplayBufferWriter(tmp_path / "b.zarr")
    ReplayBufferWriter(tmp_path / "b.zarr", overwrite=True).close()
    assert list(read_replay_buffer(tmp_path / "b.zarr")[0]) == []
    precious = tmp_path / "notes"
    precious.mkdir()
    (precious / "keep.txt").write_text("x")
    with pytest.raises(UserError, match="not a zarr store; refusing to delete it"):
        ReplayBufferWriter(precious, overwrite=True)
    assert (precious / "keep.txt").exists()

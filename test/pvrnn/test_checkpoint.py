"""Checkpoints (`efe_glean_ros.pvrnn.checkpoint`): an exact round trip, and one clear
ValueError for a missing, truncated, tampered, mismatched or code-carrying file — the last
refused without running its code."""

from __future__ import annotations

import os
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from efe_glean_ros.pvrnn.checkpoint import (
    FORMAT,
    data_sha256,
    export_model,
    load_checkpoint,
    load_model,
    save_checkpoint,
    thin_log,
)
from efe_glean_ros.pvrnn.config import preset
from efe_glean_ros.pvrnn.model import PVRNN


def saved(tmp_path: Path, exp: int = 2, name: str = "m.pt", **extra) -> tuple[Path, PVRNN, list]:
    g = torch.Generator().manual_seed(0)
    model = PVRNN(preset(exp), g)
    data = np.random.default_rng(0).uniform(0, 3, (4, 5, model.config.obs_dim))
    model.set_normalisation(data)
    a_mu, a_sigma = model.zero_adaptive(4, 5)
    a_mu = [torch.randn(a.shape, generator=g) for a in a_mu]
    log = [{"epoch": 10, "loss": 1.5, "rec": 1.0, "kl": 0.5}]
    path = save_checkpoint(tmp_path / name, model, a_mu, a_sigma, data_sha=data_sha256(data),
                           data_shape=(4, 5, model.config.obs_dim), seed=3, epoch=10, log=log,
                           data_meta={"exp": exp, "seed": 0}, revision="abc", **extra)
    return path, model, [a_mu, a_sigma, data]


def test_round_trip_is_exact(tmp_path):
    path, model, (a_mu, a_sigma, data) = saved(tmp_path)
    loaded, meta = load_model(path)
    assert loaded.config == model.config
    for key, value in model.state_dict().items():
        assert torch.equal(value, loaded.state_dict()[key]), key
    for a, b in zip((*a_mu, *a_sigma), (*meta["adaptive"]["mu"], *meta["adaptive"]["sigma"]),
                    strict=True):
        assert torch.equal(a, b)
    assert meta["seed"] == 3 and meta["epoch"] == 10 and meta["git_revision"] == "abc"
    assert meta["data_sha256"] == data_sha256(data) and meta["data_shape"] == [4, 5, 10]
    assert meta["log"][0]["loss"] == 1.5 and meta["format"] == FORMAT
    eps = model.zero_eps(4, 5)
    with torch.no_grad():
        torch.testing.assert_close(loaded(a_mu, a_sigma, eps).raw, model(a_mu, a_sigma, eps).raw,
                                   rtol=0, atol=0)
    torch.load(path, weights_only=True)  # plain data all the way down


def test_resume_state_round_trips(tmp_path):
    opt_model = PVRNN(preset(1))
    optimizer = torch.optim.Adam(opt_model.parameters(), lr=1e-3)
    opt_model(*opt_model.zero_adaptive(2, 3), opt_model.zero_eps(2, 3)).raw.sum().backward()
    optimizer.step()
    rng = torch.Generator().manual_seed(5)
    path, _, _ = saved(tmp_path, optimizer_state=optimizer.state_dict(),
                       rng_state=rng.get_state())
    blob = load_checkpoint(path)
    fresh = torch.optim.Adam(PVRNN(preset(1)).parameters(), lr=1e-3)
    fresh.load_state_dict(blob["optimizer"])
    assert torch.equal(blob["rng_state"], rng.get_state())


def test_export_drops_resume_state_and_thins_the_log(tmp_path):
    model = PVRNN(preset(1))
    optimizer = torch.optim.Adam(model.parameters())
    log = [{"epoch": 10 * k, "loss": float(k)} for k in range(1, 2001)]
    path = save_checkpoint(tmp_path / "full.pt", model, *model.zero_adaptive(2, 3),
                           data_sha="x", data_shape=(2, 3, 10), seed=0, epoch=20000, log=log,
                           optimizer_state=optimizer.state_dict(),
                           rng_state=torch.Generator().get_state())
    small = export_model(path, tmp_path / "ship" / "exp1.pt", max_log=100)
    blob = load_checkpoint(small)
    assert "optimizer" not in blob and "rng_state" not in blob
    assert len(blob["log"]) <= 101 and blob["log"][-1] == log[-1] and blob["log"][0] == log[0]
    assert small.stat().st_size < path.stat().st_size
    loaded, _ = load_model(small)
    for key, value in model.state_dict().items():
        assert torch.equal(value, loaded.state_dict()[key])
    assert thin_log(log[:5], 100) == log[:5]
    # the same checkpoint exported again, under another name, gives the same bytes
    again = export_model(path, tmp_path / "elsewhere.pt", max_log=100)
    assert again.read_bytes() == small.read_bytes()


def test_missing_file(tmp_path):
    with pytest.raises(ValueError, match="no such checkpoint"):
        load_model(tmp_path / "nothing.pt")


def test_truncated_and_garbage_files(tmp_path):
    path, _, _ = saved(tmp_path)
    raw = path.read_bytes()
    for cut in (10, len(raw) // 2, len(raw) - 30):
        bad = tmp_path / f"cut{cut}.pt"
        bad.write_bytes(raw[:cut])
        with pytest.raises(ValueError, match=str(bad)):
            load_model(bad)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(os.urandom(2000))
    with pytest.raises(ValueError, match="junk.pt"):
        load_model(junk)


def test_flipped_weight_bytes_are_detected(tmp_path):
    path, _, _ = saved(tmp_path)
    raw = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as z:  # the largest stored tensor: w_dd of layer 0
        info = max((i for i in z.infolist() if "/data/" in i.filename),
                   key=lambda i: i.file_size)
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    raw[start + info.file_size // 2] ^= 0x40
    tampered = tmp_path / "tampered.pt"
    tampered.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="checksum"):
        load_model(tampered)


def _resave(tmp_path: Path, edit, name: str) -> Path:
    path, _, _ = saved(tmp_path)
    blob = torch.load(path, weights_only=True)
    edit(blob)
    out = tmp_path / name
    torch.save(blob, out)
    return out


def test_shapes_that_do_not_fit_the_config_are_refused(tmp_path):
    def widen(blob):
        blob["state_dict"]["layers.0.w_dd"] = torch.zeros(81, 80)

    def other_config(blob):
        blob["config"]["layers"][0]["d"] = 64

    def wrong_adaptive(blob):
        blob["adaptive"]["mu"][1] = torch.zeros(4, 5, 7)

    def missing_weight(blob):
        del blob["state_dict"]["w_out"]

    for edit, match in ((widen, r"layers\.0\.w_dd has shape \(81, 80\)"),
                        (other_config, "shape"), (wrong_adaptive, "layer 1 A"),
                        (missing_weight, "missing")):
        with pytest.raises(ValueError, match=match):
            load_model(_resave(tmp_path, edit, f"{edit.__name__}.pt"))


def test_not_a_checkpoint(tmp_path):
    listed = tmp_path / "list.pt"
    torch.save([torch.zeros(2)], listed)
    with pytest.raises(ValueError, match="dict"):
        load_model(listed)
    with pytest.raises(ValueError, match="missing"):
        load_model(_resave(tmp_path, lambda b: b.pop("config"), "noconfig.pt"))
    with pytest.raises(ValueError, match="format"):
        load_model(_resave(tmp_path, lambda b: b.update(format="other/9"), "fmt.pt"))


class _Payload:
    """Unpickling this runs code: it would create the marker file."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def test_pickle_with_code_is_refused_without_running_it(tmp_path):
    marker = tmp_path / "code-ran"
    for fmt in ("zip", "legacy"):
        path = tmp_path / f"evil-{fmt}.pt"
        blob = {"format": FORMAT, "config": {}, "payload": _Payload(marker)}
        if fmt == "zip":
            torch.save(blob, path)
        else:
            with open(path, "wb") as f:
                pickle.dump(blob, f, protocol=2)
        with pytest.raises(ValueError, match="not a weights-only checkpoint"):
            load_model(path)
        assert not marker.exists(), "loading ran the pickle's code"
    torch.load(tmp_path / "evil-zip.pt", weights_only=False)  # the payload does work ...
    assert marker.exists()  # ... so the refusal above is what kept it from running


def test_git_revision_names_a_commit_and_flags_edited_code():
    """Every result names its code: a full commit id, '+dirty' when the code differs."""
    import re

    from efe_glean_ros.common.provenance import git_revision

    assert re.fullmatch(r"[0-9a-f]{40}(\+dirty)?|unknown", git_revision())

"""Damaged caches are noticed before use, said in one line, and rebuilt: real files, real runs, real stores."""

from __future__ import annotations

import shutil

import h5py
import numpy as np
import pytest

from benchmark.cli import main
from benchmark.planning.work import stage_path
from benchmark.study.design import load_study
from tasks import integrity
from tasks.datasets import dataset_path, load_demos
from tasks.errors import InputError
from tests.runner.conftest import MICRO, TASK, results_with_dataset, write_study


def flip_action_bytes(path, count: int = 56) -> None:
    """Overwrite `count` bytes inside demo_0/actions in place (the file stays a valid HDF5 file)."""
    with h5py.File(path, "r") as f:
        offset = f["data/demo_0/actions"].id.get_offset()
    with open(path, "r+b") as f:
        f.seek(offset + 100)
        data = bytearray(f.read(count))
        f.seek(offset + 100)
        f.write(bytes(b ^ 0x5A for b in data))


def truncate(path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[:len(data) // 2])


def test_load_demos_refuses_damaged_or_unreadable(tmp_path, small_dataset):
    good = tmp_path / "good.hdf5"
    shutil.copyfile(small_dataset, good)
    shutil.copyfile(integrity.digest_path(small_dataset), integrity.digest_path(good))
    assert load_demos(good, 2).num_demos == 2
    flip_action_bytes(good)
    with h5py.File(good, "r") as f:  # still readable, and wrong: only the digest can tell
        assert not np.array_equal(f["data/demo_0/actions"][()], h5py.File(small_dataset, "r")["data/demo_0/actions"][()])
    with pytest.raises(InputError, match="differs from the .* recorded when it was written"):
        load_demos(good, 2)
    # A file without a digest (a user's own) is still checked for being a readable dataset.
    integrity.digest_path(good).unlink()
    truncate(good)
    with pytest.raises(InputError, match=f"dataset {good}: not a readable ccil-bench dataset"):
        load_demos(good, 2)


# The micro study's dynamics-only experiment: a cached dynamics model without any evaluation (fast).
DYNAMICS_ONLY = MICRO[:MICRO.index("[[experiment]]")] + MICRO[MICRO.index('[[experiment]]\nname = "local_lipschitz"'):]


def test_damaged_caches_reported_and_rebuilt(tmp_path, small_dataset, capsys):
    results = results_with_dataset(tmp_path / "results", small_dataset)
    study_file = write_study(tmp_path, DYNAMICS_ONLY, "micro.toml")
    cached = dataset_path(TASK, 0, results)

    # A cached dataset with flipped bytes: the dry run says it cannot be used.
    flip_action_bytes(cached)
    assert main(["run", str(study_file), "--dry-run", "--results-dir", str(results)]) == 0
    out = capsys.readouterr().out
    assert "dataset GraspCube data_seed=0: cached file unusable (SHA-256" in out, out

    # The run says so in one line and collects it again (the study's 3 demos), then trains the shared
    # dynamics model; keep its bytes.
    assert main(["run", str(study_file), "--workers", "1", "--results-dir", str(results)]) == 0
    out = capsys.readouterr().out
    assert f"cached {cached}: SHA-256" in out and "rebuilding it" in out, out
    assert integrity.problem(cached) == ""
    cell = next(c for c in load_study(study_file).cells if c.stage_ids)
    model = stage_path(results, cell, "dynamics")
    first = model.read_bytes()
    assert integrity.problem(model) == ""

    # Another study reuses the cached model; damage it first: the run says so and trains it again.
    more = write_study(tmp_path, DYNAMICS_ONLY.replace('name = "micro"', 'name = "micro2"'), "micro2.toml")
    truncate(model)
    capsys.readouterr()
    assert main(["run", str(more), "--dry-run", "--results-dir", str(results)]) == 0
    out = capsys.readouterr().out
    assert "cached file unusable (SHA-256" in out and "to compute again, used by 1 cell(s)" in out, out
    assert main(["run", str(more), "--workers", "1", "--results-dir", str(results)]) == 0
    out = capsys.readouterr().out
    assert f"cached {model}: SHA-256" in out and "rebuilding it" in out, out
    assert "dynamics GraspCube ccil demos=3 seed=0: computed" in out
    assert model.read_bytes() == first  # the same model gives the same bytes
    assert integrity.problem(model) == ""

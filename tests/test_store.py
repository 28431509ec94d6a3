"""Tests for oracle.store: HDF5 sample store (physics-free)."""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import os
import re
import subprocess
import sys
from datetime import datetime

import h5py
import numpy as np
import pytest

from oracle.store import FORMAT, RunRecord, SampleStore, StoreError, compute_key

NAN = float("nan")
INF = float("inf")


def make_record(**overrides) -> RunRecord:
    base = dict(
        experiment="transit",
        inputs={"R_cell": 4e-6, "mu": 30.8, "Dp_over_L": 0.1 + 0.2},
        outputs={"T": NAN, "strain_max": 0.123456789012345678},
        histories={
            "t": np.linspace(0.0, 1.0, 7),
            "x_front": np.array([0.0, 1e-7, NAN, 3e-7]),
            "empty": np.array([], dtype=float),
        },
        status="blocked",
        reason="cell arrested at constriction",
        oracle_version="0.1.0",
        settings={"h_max": 2.5e-7, "n_steps": 400, "solver": "direct", "adaptive": True},
        wall_s=12.75,
        seed=7,
    )
    base.update(overrides)
    return RunRecord(**base)


def file_state(path):
    """(run names, has /.incomplete) read with plain h5py."""
    with h5py.File(path, "r") as f:
        return sorted(f["runs"].keys()), ".incomplete" in f


def assert_one_line(exc_info, path=None):
    msg = str(exc_info.value)
    assert msg and "\n" not in msg
    assert "Traceback" not in msg
    if path is not None:
        assert str(path) in msg
    return msg


# --------------------------------------------------------------------------- round trip


def test_round_trip_exact(tmp_path):
    path = tmp_path / "s.h5"
    rec = make_record()
    original = copy.deepcopy(rec)
    with SampleStore(path, "a") as store:
        key = store.append(rec)
        got = store.get(key)
    assert rec == original  # caller's record is not mutated
    assert re.fullmatch(r"[0-9a-f]{32}", key)
    assert got.key == key
    datetime.fromisoformat(got.created.replace("Z", "+00:00"))  # ISO-8601
    assert got.created.endswith("Z")
    assert got == dataclasses.replace(rec, key=key, created=got.created)

    # field by field, exact floats and arrays, types preserved
    assert got.inputs == rec.inputs and all(type(v) is float for v in got.inputs.values())
    assert got.outputs["strain_max"] == rec.outputs["strain_max"]
    assert math.isnan(got.outputs["T"])
    assert got.histories.keys() == rec.histories.keys()
    for name, arr in rec.histories.items():
        assert got.histories[name].dtype == np.float64
        np.testing.assert_array_equal(got.histories[name], arr)
    assert got.settings == rec.settings
    assert type(got.settings["adaptive"]) is bool and type(got.settings["n_steps"]) is int
    assert got.wall_s == 12.75 and got.seed == 7 and type(got.seed) is int

    # survives reopening read-only
    with SampleStore(path) as store:
        assert store.get(key) == got


def test_round_trip_numpy_scalars_and_given_created(tmp_path):
    rec = make_record(
        inputs={"a": np.float64(1.0) / 3, "b": np.float32(0.5), "n": 3},
        settings={"k": np.int64(5), "flag": np.bool_(False), "x": np.float64(1e-3)},
        seed=np.int64(11),
        created="2024-01-02T03:04:05Z",
    )
    with SampleStore(tmp_path / "s.h5", "a") as store:
        got = store.get(store.append(rec))
    assert got.created == "2024-01-02T03:04:05Z"
    assert got.inputs == {"a": 1.0 / 3, "b": 0.5, "n": 3.0}
    assert got.settings == {"k": 5, "flag": False, "x": 1e-3}
    assert type(got.settings["flag"]) is bool
    assert got.seed == 11


def test_record_equality_semantics():
    a = make_record()
    assert a == copy.deepcopy(a)  # NaN-aware
    assert a != make_record(outputs={"T": 1.0, "strain_max": 0.1})
    h = dict(a.histories, t=a.histories["t"] + 1e-15)
    assert a != make_record(histories=h)
    assert make_record(settings={"x": True}) != make_record(settings={"x": 1})


# --------------------------------------------------------------------------- key


def reference_key(experiment, inputs, settings, oracle_version):
    """The key recipe exactly as written in docs/store.md."""
    payload = {
        "experiment": experiment,
        "inputs": {k: format(float(v) + 0.0, ".11e") for k, v in inputs.items()},
        "settings": settings,
        "oracle_version": oracle_version,
    }
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode("ascii")).hexdigest()[:32]


def test_key_recipe_and_sensitivity():
    rec = make_record()
    key = compute_key(rec)
    assert key == reference_key(rec.experiment, rec.inputs, rec.settings, rec.oracle_version)
    # not part of the key: outputs, histories, status, reason, wall_s, seed, created
    assert compute_key(make_record(outputs={}, histories={}, status="ok", reason="x",
                                   wall_s=1.0, seed=99, created="2020-01-01T00:00:00Z")) == key
    # input order irrelevant; 12 significant digits
    assert compute_key(make_record(inputs=dict(reversed(list(rec.inputs.items()))))) == key
    nudged = dict(rec.inputs, R_cell=4e-6 * (1 + 1e-14))
    assert compute_key(make_record(inputs=nudged)) == key
    moved = dict(rec.inputs, R_cell=4e-6 * (1 + 1e-9))
    assert compute_key(make_record(inputs=moved)) != key
    assert compute_key(make_record(inputs=dict(rec.inputs, mu=-0.0))) == \
        compute_key(make_record(inputs=dict(rec.inputs, mu=0.0)))
    # part of the key
    assert compute_key(make_record(experiment="relax")) != key
    assert compute_key(make_record(oracle_version="0.2.0")) != key
    assert compute_key(make_record(settings=dict(rec.settings, n_steps=401))) != key


def test_given_key_must_match_content(tmp_path):
    rec = make_record()
    with SampleStore(tmp_path / "s.h5", "a") as store:
        assert store.append(dataclasses.replace(rec, key=compute_key(rec))) == compute_key(rec)
        with pytest.raises(StoreError, match="does not match"):
            store.append(make_record(experiment="relax", key="0" * 32))
        assert len(store) == 1


# --------------------------------------------------------------------------- validation


BAD_RECORDS = {
    "status": dict(status="done"),
    "status_type": dict(status=None),
    "input_nan": dict(inputs={"R_cell": NAN}),
    "input_inf": dict(inputs={"R_cell": INF}),
    "input_neg_inf": dict(inputs={"R_cell": -INF}),
    "input_str": dict(inputs={"R_cell": "4e-6"}),
    "input_bool": dict(inputs={"R_cell": True}),
    "input_complex": dict(inputs={"R_cell": 1 + 2j}),
    "input_array": dict(inputs={"R_cell": np.array([1.0, 2.0])}),
    "input_huge_int": dict(inputs={"R_cell": 10**400}),
    "input_name_empty": dict(inputs={"": 1.0}),
    "input_name_slash": dict(inputs={"a/b": 1.0}),
    "input_name_nonstr": dict(inputs={3: 1.0}),
    "inputs_not_dict": dict(inputs=[("a", 1.0)]),
    "output_inf": dict(outputs={"T": INF}),
    "output_str": dict(outputs={"T": "n/a"}),
    "output_name_slash": dict(outputs={"T/s": 1.0}),
    "history_2d": dict(histories={"h": np.zeros((2, 3))}),
    "history_0d": dict(histories={"h": np.float64(1.0)}),
    "history_inf": dict(histories={"h": np.array([0.0, INF])}),
    "history_str": dict(histories={"h": np.array(["a", "b"])}),
    "history_complex": dict(histories={"h": np.array([1j])}),
    "history_name_slash": dict(histories={"h/1": np.zeros(3)}),
    "history_name_empty": dict(histories={"": np.zeros(3)}),
    "setting_none": dict(settings={"x": None}),
    "setting_list": dict(settings={"x": [1, 2]}),
    "setting_nan": dict(settings={"x": NAN}),
    "setting_name_empty": dict(settings={"": 1}),
    "experiment_empty": dict(experiment=""),
    "oracle_version_nonstr": dict(oracle_version=1),
    "reason_nonstr": dict(reason=None),
    "wall_s_nan": dict(wall_s=NAN),
    "wall_s_negative": dict(wall_s=-1.0),
    "seed_float": dict(seed=1.5),
    "seed_bool": dict(seed=True),
    "created_garbage": dict(created="yesterday"),
    "key_garbage": dict(key="not-a-key"),
}


@pytest.mark.parametrize("name", sorted(BAD_RECORDS))
def test_bad_record_raises_and_writes_nothing(tmp_path, name):
    path = tmp_path / "s.h5"
    with SampleStore(path, "a") as store:
        good_key = store.append(make_record(experiment="static"))
    before = file_state(path)

    bad = make_record(**BAD_RECORDS[name])
    with pytest.raises(StoreError) as ei:
        SampleStore.validate_record(bad)
    assert_one_line(ei)
    with SampleStore(path, "a") as store:
        with pytest.raises(StoreError):
            store.append(bad)
        assert store.keys() == [good_key]
    assert file_state(path) == before == ([good_key], False)


def test_validate_record_accepts_good_and_rejects_non_record():
    SampleStore.validate_record(make_record())
    SampleStore.validate_record(make_record(outputs={"T": NAN}, histories={}, reason=""))
    for status in ("passed", "blocked", "failed", "ok"):
        SampleStore.validate_record(make_record(status=status))
    with pytest.raises(StoreError):
        SampleStore.validate_record({"experiment": "transit"})


def test_failure_during_write_leaves_nothing(tmp_path, monkeypatch):
    path = tmp_path / "s.h5"
    with SampleStore(path, "a") as store:
        k0 = store.append(make_record(experiment="static"))

        def boom(self, *a, **kw):
            raise OSError("simulated disk failure")

        monkeypatch.setattr(h5py.Group, "create_dataset", boom)
        with pytest.raises(StoreError, match="simulated disk failure") as ei:
            store.append(make_record())
        assert_one_line(ei, path)
        monkeypatch.undo()
        assert store.keys() == [k0]
        assert compute_key(make_record()) not in store
        # the store still works afterwards
        k1 = store.append(make_record())
        assert store.keys() == [k0, k1]
    assert file_state(path) == (sorted([k0, k1]), False)


# --------------------------------------------------------------------------- /.incomplete


def test_incomplete_leftovers_ignored_by_readers_and_removed_on_append_open(tmp_path):
    path = tmp_path / "s.h5"
    with SampleStore(path, "a") as store:
        k0 = store.append(make_record(experiment="static"))
    leftover = compute_key(make_record())
    with h5py.File(path, "r+") as f:  # simulate a crash mid-append
        g = f.create_group(f".incomplete/{leftover}")
        g.attrs["experiment"] = "transit"
        g.create_group("inputs").attrs["R_cell"] = 4e-6

    with SampleStore(path, "r") as store:
        assert len(store) == 1 and store.keys() == [k0]
        assert leftover not in store
        assert [r.key for r in store.records()] == [k0]
        assert list(store.table()["key"]) == [k0]
        with pytest.raises(StoreError, match="no run"):
            store.get(leftover)
    assert file_state(path) == ([k0], True)  # "r" never modifies

    with SampleStore(path, "a") as store:
        assert len(store) == 1
    assert file_state(path) == ([k0], False)
    with SampleStore(path, "a") as store:  # and the leftover key can now be written
        assert store.append(make_record()) == leftover


# --------------------------------------------------------------------------- duplicates


def test_duplicate_key_raises_unless_overwrite(tmp_path):
    path = tmp_path / "s.h5"
    first = make_record(outputs={"T": 1.0})
    with SampleStore(path, "a") as store:
        key = store.append(first)
        same_inputs = make_record(outputs={"T": 2.0}, status="passed", seed=8)
        with pytest.raises(StoreError, match="duplicate") as ei:
            store.append(same_inputs)
        assert_one_line(ei, path)
        assert len(store) == 1
        assert store.get(key).outputs == {"T": 1.0}
        assert store.append(same_inputs, overwrite=True) == key
        assert len(store) == 1
        got = store.get(key)
        assert got.outputs == {"T": 2.0} and got.status == "passed" and got.seed == 8
    assert file_state(path) == ([key], False)


# --------------------------------------------------------------------------- opening


def _store_file(tmp_path, n=5):
    path = tmp_path / "good.h5"
    with SampleStore(path, "a") as store:
        for i in range(n):
            store.append(make_record(inputs={"R_cell": 4e-6 + i * 1e-7}))
    return path


def test_missing_file(tmp_path):
    path = tmp_path / "nope.h5"
    with pytest.raises(StoreError) as ei:
        SampleStore(path)
    assert "no such" in assert_one_line(ei, path)
    assert not path.exists()


def test_create_in_append_mode(tmp_path):
    path = tmp_path / "new.h5"
    with SampleStore(path, "a") as store:
        assert len(store) == 0 and store.keys() == []
    with h5py.File(path, "r") as f:
        assert f.attrs["format"] == FORMAT
        assert int(f.attrs["format_version"]) == 1
        datetime.fromisoformat(f.attrs["created"].replace("Z", "+00:00"))
        assert isinstance(f["runs"], h5py.Group) and len(f["runs"]) == 0


@pytest.mark.parametrize("mode", ["r", "a"])
@pytest.mark.parametrize("content", [b"", b"time,T\n0,1\n", b"\x89HDF\r\n\x1a\n"[:4] + b"junk" * 100])
def test_not_hdf5(tmp_path, mode, content):
    path = tmp_path / "x.h5"
    path.write_bytes(content)
    with pytest.raises(StoreError) as ei:
        SampleStore(path, mode)
    assert "not an HDF5 file" in assert_one_line(ei, path)
    assert path.read_bytes() == content  # never clobbered


@pytest.mark.parametrize("mode", ["r", "a"])
@pytest.mark.parametrize("fraction", [0.9, 0.5, 0.1])
def test_truncated(tmp_path, mode, fraction):
    good = _store_file(tmp_path)
    data = good.read_bytes()
    path = tmp_path / "trunc.h5"
    path.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(StoreError) as ei:
        SampleStore(path, mode)
    assert "corrupt" in assert_one_line(ei, path)


@pytest.mark.parametrize("mode", ["r", "a"])
def test_corrupted_superblock(tmp_path, mode):
    good = _store_file(tmp_path)
    data = bytearray(good.read_bytes())
    data[8:48] = b"\xff" * 40  # keep the signature, smash the rest of the superblock
    path = tmp_path / "corrupt.h5"
    path.write_bytes(bytes(data))
    assert h5py.is_hdf5(path)
    with pytest.raises(StoreError) as ei:
        SampleStore(path, mode)
    assert "corrupt" in assert_one_line(ei, path)


@pytest.mark.parametrize("mode", ["r", "a"])
def test_foreign_hdf5(tmp_path, mode):
    path = tmp_path / "foreign.h5"
    with h5py.File(path, "w") as f:
        f["runs/x"] = np.arange(3)
        f.attrs["format"] = "something-else"
    before = path.read_bytes()
    with pytest.raises(StoreError) as ei:
        SampleStore(path, mode)
    assert "not a sample store" in assert_one_line(ei, path)
    assert path.read_bytes() == before

    path2 = tmp_path / "plain.h5"
    with h5py.File(path2, "w") as f:
        f["data"] = np.arange(3)
    with pytest.raises(StoreError, match="not a sample store"):
        SampleStore(path2, mode)


def test_unsupported_format_version_and_missing_runs(tmp_path):
    path = tmp_path / "v2.h5"
    with h5py.File(path, "w") as f:
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = 2
        f.create_group("runs")
    with pytest.raises(StoreError, match="format_version 2") as ei:
        SampleStore(path)
    assert_one_line(ei, path)
    with h5py.File(path, "w") as f:
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = 1
    with pytest.raises(StoreError, match="missing /runs"):
        SampleStore(path, "a")


def test_bad_mode_and_directory(tmp_path):
    with pytest.raises(StoreError, match="invalid mode"):
        SampleStore(tmp_path / "s.h5", "w")
    assert not (tmp_path / "s.h5").exists()
    with pytest.raises(StoreError, match="directory"):
        SampleStore(tmp_path, "a")


def test_file_locked_by_other_writer(tmp_path):
    path = tmp_path / "s.h5"
    code = (
        "import sys\n"
        "from oracle.store import SampleStore, StoreError\n"
        "try:\n"
        "    SampleStore(sys.argv[1], 'a')\n"
        "except StoreError as e:\n"
        "    print('StoreError:', e)\n"
    )
    with SampleStore(path, "a"):
        out = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True,
                             text=True, timeout=30, cwd=os.path.dirname(os.path.dirname(__file__)))
    if "StoreError" not in out.stdout and out.returncode == 0:
        pytest.skip("HDF5 file locking disabled on this system")
    assert out.stdout.startswith("StoreError:") and "lock" in out.stdout, out.stdout + out.stderr
    assert out.stdout.count("\n") == 1


def test_corrupted_run_group_read_gives_store_error(tmp_path):
    path = _store_file(tmp_path, n=2)
    with SampleStore(path) as store:
        k0, k1 = store.keys()
    with h5py.File(path, "r+") as f:
        del f[f"runs/{k1}/inputs"]
        del f[f"runs/{k0}"].attrs["status"]
    with SampleStore(path) as store:
        with pytest.raises(StoreError, match=k1):
            store.get(k1)
        with pytest.raises(StoreError, match=k0):
            store.get(k0)
        with pytest.raises(StoreError):
            list(store.records())
        with pytest.raises(StoreError):
            store.table()


# --------------------------------------------------------------------------- modes / lifecycle


def test_read_only_and_closed(tmp_path):
    path = _store_file(tmp_path, n=1)
    before = file_state(path)
    store = SampleStore(path, "r")
    with pytest.raises(StoreError, match="read-only"):
        store.append(make_record(experiment="relax"))
    store.close()
    store.close()  # idempotent
    for op in (len, lambda s: s.keys(), lambda s: s.get("0" * 32), lambda s: s.table(),
               lambda s: list(s.records()), lambda s: s.append(make_record())):
        with pytest.raises(StoreError, match="closed"):
            op(store)
    assert file_state(path) == before


# --------------------------------------------------------------------------- queries


def _mixed_store(path):
    recs = [
        make_record(experiment="transit", inputs={"R_cell": 4e-6, "mu": 30.8},
                    outputs={"T": 0.5}, status="passed", wall_s=1.0),
        make_record(experiment="transit", inputs={"R_cell": 5e-6, "mu": 30.8},
                    outputs={"T": NAN}, status="blocked", wall_s=2.0),
        make_record(experiment="relax", inputs={"R_cell": 4e-6, "k": 0.01},
                    outputs={"tau": 3.0}, status="ok", wall_s=3.0),
        make_record(experiment="indent", inputs={"depth": 1e-6},
                    outputs={}, status="failed", reason="diverged", wall_s=4.0),
    ]
    with SampleStore(path, "a") as store:
        keys = [store.append(r) for r in recs]
    return keys


def test_records_filters_and_order(tmp_path):
    path = tmp_path / "s.h5"
    keys = _mixed_store(path)
    with SampleStore(path) as store:
        assert store.keys() == keys  # append order
        assert list(store) == keys
        assert len(store) == 4
        assert all(k in store for k in keys)
        assert "0" * 32 not in store and "runs" not in store and "a/b" not in store and 3 not in store
        assert [r.key for r in store.records()] == keys
        assert [r.key for r in store.records(experiment="transit")] == keys[:2]
        assert [r.key for r in store.records(status="blocked")] == [keys[1]]
        assert [r.key for r in store.records(experiment="transit", status="passed")] == [keys[0]]
        assert [r.key for r in store.records(status=("ok", "failed"))] == keys[2:]
        assert list(store.records(experiment="static")) == []
        with pytest.raises(StoreError, match="unknown status"):
            store.records(status="pass")  # typo caught eagerly
        with pytest.raises(StoreError, match="no run"):
            store.get("0" * 32)


def test_table(tmp_path):
    path = tmp_path / "s.h5"
    keys = _mixed_store(path)
    with SampleStore(path) as store:
        t = store.table()
        assert set(t) == {"key", "experiment", "status", "reason", "wall_s", "seed", "in.R_cell", "in.mu",
                          "in.k", "in.depth", "out.T", "out.tau"}
        assert all(len(c) == 4 for c in t.values())
        assert list(t["key"]) == keys
        assert list(t["status"]) == ["passed", "blocked", "ok", "failed"]
        np.testing.assert_array_equal(t["wall_s"], [1.0, 2.0, 3.0, 4.0])
        np.testing.assert_array_equal(t["in.R_cell"], [4e-6, 5e-6, 4e-6, NAN])
        np.testing.assert_array_equal(t["in.mu"], [30.8, 30.8, NAN, NAN])
        np.testing.assert_array_equal(t["out.T"], [0.5, NAN, NAN, NAN])
        assert t["in.mu"].dtype == np.float64

        tt = store.table(experiment="transit")
        assert set(tt) == {"key", "experiment", "status", "reason", "wall_s", "seed", "in.R_cell", "in.mu", "out.T"}
        assert list(tt["key"]) == keys[:2]

        empty = store.table(experiment="static")
        assert set(empty) == {"key", "experiment", "status", "reason", "wall_s", "seed"}
        assert all(len(c) == 0 for c in empty.values())


# --------------------------------------------------------------------------- plain h5py


def test_layout_readable_with_plain_h5py(tmp_path):
    path = tmp_path / "s.h5"
    rec = make_record()
    with SampleStore(path, "a") as store:
        key = store.append(rec)
    with h5py.File(path, "r") as f:
        assert f.attrs["format"] == "neutrophil-transit-store"
        assert f.attrs["format_version"] == 1
        assert isinstance(f.attrs["created"], str)
        assert list(f["runs"]) == [key]
        assert ".incomplete" not in f
        run = f["runs"][key]
        assert set(run.attrs) == {"experiment", "status", "reason", "oracle_version", "wall_s",
                                  "seed", "created", "key", "settings_json"}
        assert run.attrs["experiment"] == "transit"
        assert run.attrs["key"] == key
        assert run.attrs["wall_s"] == 12.75 and run.attrs["seed"] == 7
        assert json.loads(run.attrs["settings_json"]) == rec.settings
        assert dict(run["inputs"].attrs) == rec.inputs
        assert run["outputs"].attrs["strain_max"] == rec.outputs["strain_max"]
        assert np.isnan(run["outputs"].attrs["T"])
        assert set(run["histories"]) == set(rec.histories)
        np.testing.assert_array_equal(run["histories/x_front"][()], rec.histories["x_front"])
        assert run["histories/t"].dtype == np.float64


def test_settings_added_after_050_keep_the_keys_of_runs_they_leave_alone():
    """Resolution.as_dict (a store key's settings) names short_edge_ratio only off its
    transit default, so transit runs keep their 0.5.0 keys while indentation runs, whose
    presets re-mesh later (0.42), get keys of their own."""
    from oracle.experiments.indent import indent_resolution
    from oracle.solver import Resolution

    for name in ("coarse", "default", "fine"):
        assert "short_edge_ratio" not in Resolution.named(name).as_dict()
        assert "long_edge_ratio" not in Resolution.named(name).as_dict()
        assert indent_resolution(name).as_dict()["short_edge_ratio"] == 0.42

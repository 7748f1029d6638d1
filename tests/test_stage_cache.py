"""The stage cache (granflow.stage_cache): a restored result is the computed one byte for
byte and runs none of the stage; a change of the config, an input's bytes or path, a file a
config key names or granflow's code misses; a damaged entry is computed again; results that
cannot be keyed run uncached; `granflow cache` shows and clears the entries."""

import json

import h5py
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

import granflow
from granflow import config, stage_cache
from granflow.cli import main
from granflow.stage_cache import CONFIG_FILES, StageCache, stage_key
from granflow.stages import synth as synth_stage

# a small recording (beads 2 px across: the synth-only tests need no measurable texture)
SCENE = {"synth.frames": 8, "camera.mm_per_px": 1.0}
MEASURED = {"synth.frames": 16, "camera.mm_per_px": 0.5}


def cfg_of(tmp_path, scene=SCENE, **values):
    return config.load(None).updated({**scene, "run.stage_cache": True,
                                      "run.cache": str(tmp_path / "cache"), **values})


def datasets(path):
    """Every dataset and attribute of an HDF5 file but its provenance's date, command and
    [run] settings (the caches), which record how it was made."""
    out = {}
    with h5py.File(path) as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                out[name] = obj[()]
            out.update({f"{name}@{k}": v for k, v in obj.attrs.items()
                        if k not in ("date_utc", "command_line", "config_toml")})
            if "config_toml" in obj.attrs:
                out[f"{name}@config"] = str(obj.attrs["config_toml"]).partition("[run]")[0]
        f.visititems(visit)
        out.update({f"@{k}": v for k, v in f.attrs.items()})
    return out


def assert_same_data(a, b):
    x, y = datasets(a), datasets(b)
    assert set(x) == set(y)
    for k in x:
        assert np.array_equal(np.asarray(x[k]), np.asarray(y[k]),
                              equal_nan=np.asarray(x[k]).dtype.kind == "f"), k


def refuse(*_args, **_kwargs):
    raise AssertionError("the stage ran although its result is in the cache")


def test_a_restored_result_is_the_computed_one_and_runs_none_of_the_stage(tmp_path,
                                                                         monkeypatch):
    cfg = cfg_of(tmp_path)
    first = granflow.synth(tmp_path / "a", cfg, progress=False)
    assert len(StageCache.of(cfg.run.cache).entries()) == 1
    monkeypatch.setattr(synth_stage, "run", refuse)
    second = granflow.synth(tmp_path / "b", cfg, progress=False)
    assert second == tmp_path / "b" / "frames.h5"
    assert second.read_bytes() == first.read_bytes()
    monkeypatch.undo()
    plain = granflow.synth(tmp_path / "c", cfg.updated({"run.stage_cache": False}),
                           progress=False)
    assert_same_data(plain, second)  # the same as a run without the cache, date aside


def test_piv_is_keyed_by_its_input_bytes(tmp_path, monkeypatch):
    cfg = cfg_of(tmp_path, MEASURED)
    frames = granflow.synth(tmp_path / "s", cfg, progress=False)
    piv = granflow.measure(frames, tmp_path / "p1", cfg, progress=False)
    names = sorted(p.name for p in piv.parent.iterdir() if not p.name.startswith("."))
    again = granflow.measure(frames, tmp_path / "p2", cfg, progress=False)
    assert again.read_bytes() == piv.read_bytes()
    assert sorted(p.name for p in again.parent.iterdir() if not p.name.startswith(".")) \
        == names
    assert (again.parent / "profile.csv").read_bytes() == (piv.parent / "profile.csv").read_bytes()
    # another recording under the same name: computed, not read back
    other = granflow.synth(tmp_path / "t", cfg.updated({"synth.seed": 2}), progress=False)
    frames.write_bytes(other.read_bytes())
    redone = granflow.measure(frames, tmp_path / "p3", cfg, progress=False)
    assert not np.array_equal(datasets(redone)["entry/profile/omega"],
                              datasets(piv)["entry/profile/omega"], equal_nan=True)
    assert len(StageCache.of(cfg.run.cache).entries()) == 4  # two synths, two pivs


def test_what_the_key_holds(tmp_path, monkeypatch):
    cfg = cfg_of(tmp_path)
    profile = tmp_path / "profile.csv"
    pd.DataFrame({"r_mm": [57.0, 99.0], "omega": [0.15, 0.0]}).to_csv(profile, index=False)
    cfg = cfg.updated({"synth.profile": str(profile)})
    base = stage_key("synth", cfg, [])
    assert stage_key("synth", cfg.updated({"run.threads": 1, "run.cache": "off"}), []) == base
    assert stage_key("synth", cfg.updated({"synth.noise": 2.5}), []) != base
    assert stage_key("piv", cfg, []) != base
    pd.DataFrame({"r_mm": [57.0, 99.0], "omega": [0.15, 0.01]}).to_csv(profile, index=False)
    assert stage_key("synth", cfg, []) != base  # the file synth.profile names changed
    changed = stage_key("synth", cfg, [])
    monkeypatch.setattr(stage_cache, "code_digest", lambda: "another granflow")
    assert stage_key("synth", cfg, []) != changed
    monkeypatch.undo()
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    a.write_text("r_mm,omega\n60,0.1\n")
    b.write_text("r_mm,omega\n60,0.1\n")
    assert stage_key("fit", cfg, [f"{a}@H=60"]) != stage_key("fit", cfg, [f"{b}@H=60"])
    assert stage_key("fit", cfg, [f"{a}@H=60"]) != stage_key("fit", cfg, [f"{a}@H=50"])
    assert json.loads(stage_key("fit", cfg, [f"{a}@H=60"]))["inputs"][0][1] == \
        stage_cache.file_digest(a)
    # what cannot be keyed: frames held in Python, a folder, a glob
    assert stage_key("piv", cfg, [np.zeros((2, 4, 4))]) is None
    assert stage_key("piv", cfg, [str(tmp_path)]) is None
    assert stage_key("piv", cfg, [str(tmp_path / "*.png")]) is None


def test_the_code_digest_covers_every_source_file():
    digest = stage_cache.code_digest()
    assert len(digest) == 64
    sources = list(stage_cache.PACKAGE.rglob("*.py"))
    assert stage_cache.PACKAGE / "band" / "_kernels.py" in sources
    assert stage_cache.PACKAGE / "stage_cache.py" in sources


def test_every_config_string_that_may_name_a_file_is_hashed():
    """A new string key naming a file must be added to CONFIG_FILES (or here, if not)."""
    not_files = {"piv.direction", "piv.background", "zones.criterion", "fit.form",
                 "phase.zones", "run.scheduler"}
    strings = {f"{section}.{name}" for section, keys in config.SCHEMA.items()
               for name, key in keys.items() if key.kind == "str"}
    assert strings == set(CONFIG_FILES) | not_files


def damage_truncate(entry):
    path = entry / "frames.h5"
    path.write_bytes(path.read_bytes()[:1000])


def damage_flip(entry):
    path = entry / "frames.h5"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def damage_manifest(entry):
    (entry / "manifest.json").write_text("{not json")


def damage_foreign(entry):
    manifest = json.loads((entry / "manifest.json").read_text())
    manifest["key"] = "another result's"
    (entry / "manifest.json").write_text(json.dumps(manifest))


def damage_missing(entry):
    (entry / "frames.h5").unlink()


@pytest.mark.parametrize("damage", [damage_truncate, damage_flip, damage_manifest,
                                    damage_foreign, damage_missing])
def test_a_damaged_entry_is_computed_again(tmp_path, monkeypatch, damage):
    cfg = cfg_of(tmp_path)
    first = granflow.synth(tmp_path / "a", cfg, progress=False)
    reference = first.read_bytes()
    (entry,) = StageCache.of(cfg.run.cache).entries()
    damage(entry)
    runs = []
    compute = synth_stage.run
    monkeypatch.setattr(synth_stage, "run", lambda *a: runs.append(1) or compute(*a))
    again = granflow.synth(tmp_path / "b", cfg, progress=False)
    assert runs == [1]
    assert_same_data(first, again)
    assert not [p for p in (tmp_path / "b").iterdir() if p.name.startswith(".frames")]
    # the entry was replaced by a sound one, read back the next time
    monkeypatch.setattr(synth_stage, "run", refuse)
    third = granflow.synth(tmp_path / "c", cfg, progress=False)
    assert third.read_bytes() == again.read_bytes()
    assert len(reference) > 0


def test_off_by_default_and_with_run_cache_off(tmp_path):
    cfg = cfg_of(tmp_path).updated({"run.stage_cache": False})
    granflow.synth(tmp_path / "a", cfg, progress=False)
    assert StageCache.of(cfg.run.cache).entries() == []
    granflow.synth(tmp_path / "b", cfg.updated({"run.stage_cache": True, "run.cache": "off"}),
                   progress=False)
    assert not (tmp_path / "cache" / "stage").exists()


def test_granflow_cache_shows_and_clears_the_stage_entries(tmp_path):
    cfg = cfg_of(tmp_path)
    granflow.synth(tmp_path / "a", cfg, progress=False)
    folder = tmp_path / "cache"
    runner = CliRunner()
    shown = runner.invoke(main, ["cache", "--set", f"run.cache={folder}"])
    assert shown.exit_code == 0, shown.output
    assert "stage entries: 1 (" in shown.output
    listed = runner.invoke(main, ["cache", "-v", "--set", f"run.cache={folder}"])
    assert '"stage":"synth"' in listed.output
    cleared = runner.invoke(main, ["cache", "--clear", "--set", f"run.cache={folder}"])
    assert cleared.exit_code == 0 and "1 stage entries" in cleared.output
    assert StageCache(folder).entries() == []

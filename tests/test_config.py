import pytest

from granflow import config
from granflow.errors import InputError


def test_defaults_describe_the_paper_cell(cfg):
    assert cfg.cell.r_inner == 57.0 and cfg.cell.r_outer == 99.0
    assert cfg.camera.mm_per_px == 0.07 and cfg.camera.center_px == "auto"
    assert cfg.model.cell_size == cfg.cell.d_bulk  # 0 resolves to d_bulk


def test_file_then_set_layering(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[cell]\nfill_height = 40\n[model]\nmu_rel = 0.5\n")
    cfg = config.load(path, ("model.mu_rel=0.9", "sweep.fill_height=[20, 30]",
                             "camera.center_px=[503.5,503.5]"))
    assert cfg.cell.fill_height == 40.0
    assert cfg.model.mu_rel == 0.9
    assert cfg.sweep.fill_height == (20.0, 30.0)
    assert cfg.camera.center_px == (503.5, 503.5)


def test_resolved_config_round_trips_through_toml(cfg):
    import tomllib

    again = tomllib.loads(config.to_toml(cfg))
    again.pop("schema_version")
    assert config.validate(again) == cfg.to_dict()


@pytest.mark.parametrize(("overrides", "message"), [
    (("cell.fill_hieght=50",), "did you mean 'cell.fill_height'"),
    (("cel.fill_height=50",), "did you mean 'cell'"),
    (("cell.fill_height=abc",), "must be a number"),
    (("cell.fill_height=true",), "must be a number"),
    (("cell.r_inner=100",), "must be smaller than cell.r_outer"),
    (("cell.d_bulk=0",), "must be > 0"),
    (("model.mu_rel=-0.1",), "must be > 0"),
    (("model.neighbours=12",), "must be one of [8, 16]"),
    (("model.slips=2.5",), "must be an integer"),
    (("cell.fill_height=1",), "less than two lattice cells"),
    (("sweep.mu_rel=[0.5, 0.5]",), "lists a value twice"),
    (("sweep.fill_height=[20, -1]",), "sweep.fill_height[1] must be > 0"),
    (("camera.center_px=[1]",), '"auto" or [x, y]'),
    (("model.slips=10", "model.batches=20"), "at least model.batches"),
    (("nonsense",), "expects KEY=VALUE"),
    # absurd sizes and masks (issue 22): refused before any work
    (("sweep.fill_height=[1e6]",), "fill height 1e+06 mm is more than 4 x cell.r_outer"),
    (("cell.fill_height=400",), "cell.fill_height: fill height 400 mm is more than"),
    (("phase.fill_height_range=[10, 1000]",), "phase.fill_height_range: fill height 1000"),
    (("piv.samples_per_grain=1e-6",), "piv.samples_per_grain must be >= 2, got 1e-06"),
    (("piv.ring_width=1e-6",), "piv.ring_width = 1e-06 mm is narrower than any working pixel"),
    (("piv.ring_width=50",), "piv.ring_width = 50 mm is wider than the 42 mm between"),
    (("piv.margin=21",), "piv.margin = 21 mm on both walls covers the whole gap of 42 mm"),
    (("piv.mask_sectors=[[0, 360]]",), "[0, 360] spans a full turn or more"),
    (("piv.mask_sectors=[[-90, 300]]",), "[-90, 300] spans a full turn or more"),
    (("piv.mask_sectors=[[10, 10]]",), "[10, 10] is a sector of no width"),
    (("piv.mask_sectors=[[0, 200], [190, 5]]",), "hide the whole circle"),
])
def test_bad_values_are_refused_with_a_clear_message(overrides, message):
    with pytest.raises(InputError, match=None) as err:
        config.load(None, overrides)
    assert message in str(err.value)


def test_masks_that_leave_part_of_the_circle_are_taken():
    for sectors in ("[[350, 10]]", "[[0, 359]]", "[[0, 180], [180, 350]]", "[[-30, 30]]"):
        assert config.load(None, (f"piv.mask_sectors={sectors}",)).piv.mask_sectors


def test_bad_files(tmp_path):
    with pytest.raises(InputError, match="not found"):
        config.load(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[cell\nr_inner = 3")
    with pytest.raises(InputError, match="not valid TOML"):
        config.load(bad)
    bad.write_text("cell = 3\n")
    with pytest.raises(InputError, match="must be a \\[table\\]"):
        config.load(bad)
    bad.write_text("schema_version = 99\n")
    with pytest.raises(InputError, match="schema_version"):
        config.load(bad)


def test_every_shipped_config_is_valid():
    from pathlib import Path

    root = Path(__file__).parent.parent
    paths = sorted([*root.glob("configs/*.toml"), *root.glob("data-samples/*.toml")])
    assert len(paths) >= 5
    for path in paths:
        config.load(path)


def test_paper_config_lists_every_key(cfg):
    import tomllib
    from pathlib import Path

    text = (Path(__file__).parent.parent / "configs/paper.toml").read_text()
    listed = tomllib.loads(text)
    for section, keys in config.SCHEMA.items():
        assert set(keys) == set(listed[section]), section

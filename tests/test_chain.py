"""The whole chain of `make all` on a reduced config: simulate a truth, render it, measure
it, fit it, put it in a phase diagram, and report."""

import re

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from granflow.cli import main

COARSE = ["--set", "model.cell_size=4", "-q"]


def run(*args):
    result = CliRunner().invoke(main, [*map(str, args)])
    assert result.exit_code == 0, result.output
    return result


@pytest.mark.slow
def test_chain_end_to_end(tmp_path):
    runs = tmp_path / "runs"
    run("simulate", "-o", runs / "truth", *COARSE, "--set", "model.mu_rel=0.6",
        "--set", "cell.fill_height=40", "--set", "model.slips=4000")
    run("synth", "-o", runs / "scene", "-q", "--set", "camera.mm_per_px=0.5",
        "--set", "synth.frames=16", "--set", f"synth.profile={runs / 'truth' / 'simulate.h5'}",
        "--set", "model.mu_rel=0.6", "--set", "cell.fill_height=40")
    run("piv", runs / "scene" / "frames.h5", "-o", runs / "piv-synth", "-q")
    run("fit", f"{runs / 'piv-synth' / 'piv.h5'}@H=40", "-o", runs / "fit", *COARSE,
        "--set", "fit.slips=500", "--set", "fit.mu_rel_points=6", "--set", "fit.replicas=2",
        "--set", "model.transient=100")
    run("phase-diagram", "-o", runs / "phase", *COARSE, "--set", "sweep.mu_rel=[0.4,0.6,0.8]",
        "--set", "sweep.fill_height=[20,40]", "--set", "phase.precision=0.05",
        "--set", "phase.block=50", "--fit", runs / "fit" / "fit.h5")
    run("report", runs, "-o", runs / "report", "-q")

    with h5py.File(runs / "fit" / "fit.h5") as f:
        mu = f["mu_rel"].attrs["value"]
        assert np.isfinite(mu) and 0.3 < mu < 1.6
    with h5py.File(runs / "phase" / "phase.h5") as f:
        assert f["measured/mu_rel"][()].tolist() == [mu]
    page = (runs / "report" / "index.html").read_text()
    for png in ("piv-synth.png", "fig1c_2a_profiles.png", "phase.png", "dissipation.png",
                "fit.png"):
        assert f"src='{png}'" in page, png
        assert (runs / "report" / png).stat().st_size > 0
    assert "rendered with" in page and "<td>0.6</td>" in page
    linked = re.findall(r"src='([^']+)'", page)
    assert linked and all((runs / "report" / png).is_file() for png in linked)
    # every file a viewer opens shows its data: valid NXdata, as silx reads it
    from silx.io import nxdata

    def nxdata_groups(f):
        found = []
        f.visititems(lambda name, obj: found.append(obj) if isinstance(obj, h5py.Group)
                     and obj.attrs.get("NX_class") == "NXdata" else None)
        return found

    for path in sorted(runs.rglob("*.h5")):
        with h5py.File(path) as f:
            groups = nxdata_groups(f)
            assert groups and nxdata.get_default(f) is not None, path
            for g in groups:
                assert nxdata.is_valid_nxdata(g), f"{path}:{g.name}"


def test_report_of_a_missing_directory_is_refused(tmp_path):
    result = CliRunner().invoke(main, ["report", str(tmp_path / "nope"), "-o",
                                       str(tmp_path / "r")])
    assert result.exit_code == 2
    assert "no such run directory" in result.output

"""The command line: exit codes, messages, and what is (not) written."""

import subprocess
import sys

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from processes import interruptible

from granflow.cli import main

QUICK = ["--set", "model.slips=400", "--set", "model.transient=50", "--set",
         "model.cell_size=4", "-q"]


def invoke(*args):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


def test_version_and_help():
    assert invoke("--version").exit_code == 0
    result = invoke("--help")
    assert result.exit_code == 0 and "simulate" in result.output
    assert invoke("simulate", "--help").exit_code == 0


def test_help_does_not_load_numba():
    code = ("import sys; from click.testing import CliRunner; from granflow.cli import main; "
            "CliRunner().invoke(main, ['simulate', '--help']); print('numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("args", [
    ["--set", "cell.r_inner=120"],
    ["--set", "model.mu_rell=1"],
    ["--set", "cell.fill_height=-3"],
    ["--set", "model.cell_size=0.001"],  # a lattice far too large for memory
    ["-c", "does-not-exist.toml"],
])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, args):
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["simulate", "-o", str(out), *args])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("granflow: error:")
    assert "Traceback" not in result.output
    assert not (out / "simulate.h5").exists()


def test_malformed_config_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[model\n")
    result = CliRunner().invoke(main, ["simulate", "-c", str(bad), "-o", str(tmp_path)])
    assert result.exit_code == 2 and "not valid TOML" in result.output


def test_simulate_writes_the_contract_layout(tmp_path):
    result = invoke("simulate", "-o", str(tmp_path), *QUICK, "--set", "sweep.mu_rel=[0.5,1.0]",
                    "--set", "sweep.fill_height=[20,40,60]", "--set", "model.field=true")
    assert result.exit_code == 0
    assert (tmp_path / "simulate.png").stat().st_size > 0
    assert (tmp_path / "simulate_field.png").stat().st_size > 0
    with h5py.File(tmp_path / "simulate.h5") as f:
        n_r = f["r"].shape[0]
        assert f["mu_rel"].shape == (2,) and f["fill_height"].shape == (3,)
        assert f["omega_norm"].shape == f["omega_norm_err"].shape == (2, 3, n_r)
        assert f["zone_fraction"].shape == (2, 3, 3)
        assert f["zone_fraction"].attrs["order"] == "inner,outer,bulk"
        np.testing.assert_allclose(f["zone_fraction"][()].sum(axis=-1), 1.0)
        assert f["field/omega_norm"].shape[:2] == (2, 3)
        assert f.attrs["schema_version"] == 1
        prov = f["provenance"].attrs
        for key in ("granflow_version", "date_utc", "command_line", "config_toml", "seeds",
                    "threads"):
            assert key in prov
        assert "fill_height = [20.0, 40.0, 60.0]" in prov["config_toml"]
        assert f["profiles"].attrs["NX_class"] == "NXdata"
        assert f["profiles/omega_norm"].shape == f["omega_norm"].shape

        def check_units(name, obj):
            if isinstance(obj, h5py.Dataset):
                assert "units" in obj.attrs, name

        f.visititems(check_units)


def test_deterministic_mode_from_the_command_line(tmp_path):
    result = invoke("simulate", "-o", str(tmp_path), "-q", "--set", "model.deterministic=true",
                    "--set", "model.mu_rel=0.3", "--set", "cell.fill_height=20")
    assert result.exit_code == 0
    with h5py.File(tmp_path / "simulate.h5") as f:
        np.testing.assert_array_equal(f["zone_fraction"][0, 0], [0.0, 1.0, 0.0])
        assert np.all(f["omega_norm_err"][()] == 0)


def test_same_seed_same_output_whatever_the_thread_count(tmp_path):
    sweep = ["--set", "sweep.mu_rel=[0.6,0.9,1.2]", "--set", "sweep.fill_height=[30,70]"]
    arrays = []
    for threads in (1, 2):
        out = tmp_path / f"t{threads}"
        invoke("simulate", "-o", str(out), *QUICK, *sweep, "--set", f"run.threads={threads}",
               "--set", "run.cache=off")  # both computed, neither read back
        with h5py.File(out / "simulate.h5") as f:
            arrays.append({k: f[k][()] for k in ("omega_norm", "omega_norm_err",
                                                 "zone_fraction", "dissipation")})
            assert f["provenance"].attrs["threads"] == threads
    for key in arrays[0]:
        np.testing.assert_array_equal(arrays[0][key], arrays[1][key])
    out = tmp_path / "other-seed"
    invoke("simulate", "-o", str(out), *QUICK, *sweep, "--set", "model.seed=99")
    with h5py.File(out / "simulate.h5") as f:
        assert not np.array_equal(f["omega_norm"][()], arrays[0]["omega_norm"])


def test_ctrl_c_leaves_no_result_and_exits_130(tmp_path):
    import signal
    import time

    cmd = [sys.executable, "-m", "granflow.cli", "simulate", "-o", str(tmp_path),
           "--set", "model.slips=2000000", "--set", "sweep.fill_height=[40,80]"]
    proc = interruptible(cmd, stderr=subprocess.PIPE, text=True)
    # wait until the run has started (its first log line), then interrupt
    line = ""
    while "threads" not in line:
        line = proc.stderr.readline()
        assert line or proc.poll() is None, "simulate ended before it could be interrupted"
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []

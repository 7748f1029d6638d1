"""The campaign of issue 22 as tests, the cases outside the PIV's time base and
calibration: each input that used to hang, raise a traceback or give a wrong answer with
exit 0 now gives one line on stderr and its exit code."""

import re
import socket
import subprocess
import sys
import threading
import time

import pytest
from click.testing import CliRunner

from granflow.cli import main


def invoke(*args):
    return CliRunner().invoke(main, [*map(str, args)])


def last_line(output: str) -> str:
    assert "Traceback" not in output, output
    return output.strip().splitlines()[-1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def http_server():
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "http.server", "-b", "127.0.0.1",
                             str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 30
    while True:  # until it listens
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            break
        except OSError:
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.1)
    yield f"tcp://127.0.0.1:{port}"
    proc.kill()
    proc.wait()


@pytest.fixture
def silent_listener():
    """A socket that accepts connections and never says a word."""
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen(8)
    accepted = []

    def serve():
        while True:
            try:
                accepted.append(sock.accept()[0])
            except OSError:
                return

    threading.Thread(target=serve, daemon=True).start()
    yield f"tcp://127.0.0.1:{sock.getsockname()[1]}"
    sock.close()
    for conn in accepted:
        conn.close()


@pytest.mark.parametrize("listener", ["http_server", "silent_listener"])
def test_a_listener_that_is_not_a_dask_scheduler_fails_within_the_timeout(
        listener, request, tmp_path):
    address = request.getfixturevalue(listener)
    cmd = [sys.executable, "-m", "granflow.cli", "simulate", "-o", str(tmp_path / "out"), "-q",
           "--set", "model.cell_size=4", "--set", f'run.scheduler="{address}"', "--set",
           "run.connect_timeout=2"]
    # a hang is what is tested against: the child gets a minute, not forever
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert last_line(proc.stderr) == (
        f"granflow: error: the listener at {address} (run.scheduler) did not answer as a Dask "
        "scheduler within 2 s (run.connect_timeout): is it the scheduler's address (not its "
        "dashboard's port)?")
    assert not (tmp_path / "out" / "simulate.h5").exists()


@pytest.fixture(scope="module")
def small_scene(built_once):
    from scenes import render_once

    return render_once(built_once, "camera.mm_per_px=0.5", "synth.frames=12")


def test_measure_takes_an_array_and_a_sequence_of_frames(small_scene, tmp_path):
    """The same frames as an HDF5 file, a (T, Y, X) array and a list of 2-D frames: one
    profile (the file's frame rate, scale and axis given to the others through the config)."""
    import h5py
    import numpy as np

    import granflow

    with h5py.File(small_scene) as f:
        frames = f["frames"][()]
        attrs = dict(f["frames"].attrs)
    cfg = granflow.load_config(camera={"fps": float(attrs["fps"]),
                                       "mm_per_px": float(attrs["mm_per_px"]),
                                       "center_px": [float(v) for v in attrs["center_px"]]})
    results = {}
    for name, recording in (("file", small_scene), ("array", frames),
                            ("list", list(frames))):
        path = granflow.measure(recording, tmp_path / name, cfg, progress=False)
        with h5py.File(path) as f:
            results[name] = f["profile/omega"][()]
    assert np.all(np.isfinite(results["file"]))
    np.testing.assert_array_equal(results["array"], results["file"])
    np.testing.assert_array_equal(results["list"], results["file"])


@pytest.mark.parametrize(("args", "line"), [
    (["piv"], "granflow: error: Missing argument 'INPUT'. (see 'granflow piv --help')"),
    (["piv", "x", "--sett", "a=1"], "granflow: error: No such option '--sett'. (Did you "
     "mean one of: '--quiet', '--set'?) (see 'granflow piv --help')"),
    (["fitt"], "granflow: error: No such command 'fitt'. Did you mean 'fit'? (see 'granflow "
     "--help')"),
])
def test_a_usage_error_is_one_line_not_clicks_usage_block(args, line):
    proc = subprocess.run([sys.executable, "-m", "granflow.cli", *args], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip() == line


def test_an_absurd_sweep_is_refused_up_front_in_one_short_line(tmp_path):
    deep = invoke("phase-diagram", "-o", tmp_path / "a", "--set", "sweep.fill_height=[1e6]")
    assert deep.exit_code == 2
    assert last_line(deep.output).startswith("granflow: error: sweep.fill_height: fill height "
                                             "1e+06 mm is more than 4 x cell.r_outer")
    # a cost estimate of ~1e17 s: printed with a few digits, not in full
    dear = invoke("phase-diagram", "-o", tmp_path / "b", "--set", "sweep.fill_height=[390]",
                  "--set", "sweep.mu_rel=[0.8]", "--set", "phase.precision=1e-150", "--set",
                  "phase.max_slips=1000000000000000000", "--set", "run.threads=2")
    assert dear.exit_code == 2
    line = last_line(dear.output)
    # (its value follows phase.SECONDS_PER_NODE_STEP, the kernel's measured speed)
    took = re.search(r"is estimated to take about (\d\.\d{1,2}e\+\d{2}) days on", line)
    assert took and 1e8 < float(took.group(1)) < 1e10 and len(line) < 250, line
    assert not (tmp_path / "a").exists() or not any((tmp_path / "a").iterdir())


def test_a_drive_read_backwards_names_piv_direction_not_a_negative_frame_rate(small_scene,
                                                                             tmp_path):
    result = invoke("piv", small_scene, "-o", tmp_path, "-q", "--set", 'piv.direction="cw"')
    assert result.exit_code == 2
    line = last_line(result.output)
    assert "the inner cylinder's top turns backwards, at -" in line
    assert line.endswith('set piv.direction = "auto" (or the other of "ccw" and "cw")')
    assert "camera.fps = -" not in line


def test_ctrl_c_during_one_deep_point_stops_the_run_at_once(tmp_path):
    """One long point (H = 390 mm, 4 x r_outer, the deepest allowed): the stop flag reaches
    the kernel between its progress reports, and the continuum minimum beside it is not
    waited for (it used to run 8 more minutes after "interrupted")."""
    import signal

    from processes import interruptible

    cmd = [sys.executable, "-m", "granflow.cli", "phase-diagram", "-o", str(tmp_path),
           "--set", "sweep.fill_height=[390]", "--set", "sweep.mu_rel=[0.8]", "--set",
           "phase.precision=0.002", "--set", "run.cache=off", "--force"]
    proc = interruptible(cmd, stderr=subprocess.PIPE, text=True)
    line = ""
    while "to run" not in line:  # the sweep has started its point
        line = proc.stderr.readline()
        assert line or proc.poll() is None, "phase-diagram ended before it could be stopped"
    time.sleep(2.0)
    proc.send_signal(signal.SIGINT)
    sent = time.monotonic()
    _, err = proc.communicate(timeout=60)
    waited = time.monotonic() - sent
    assert proc.returncode == 130, err
    assert "Traceback" not in err and last_line(err).endswith("no result was written")
    # a bound on a hang, not a speed figure: the process exits within seconds, not the
    # minutes of the continuum minimum (10.1 s at a load of 13 on 2 cores: the bound is 30)
    assert waited < 30, waited

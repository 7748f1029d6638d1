"""Slow driving: the band model with ageing, window states, switches, and the dynamics CLI."""

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from granflow.band import Lattice, drives, model, profile_from_counts
from granflow.band import switching as sw
from granflow.band.ageing import Ageing, TimeRun, slip_angle
from granflow.cli import main
from granflow.errors import InputError

ANGLE = slip_angle(2.0, 99.0)
QUICK = ["--set", "dynamics.turns=4", "--set", "dynamics.max_turns=4", "--set",
         "model.transient=100", "-q"]


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def _lattice(cell=2.0):
    return Lattice(57.0, 99.0, 72.0, cell, 0.3)


def test_without_ageing_the_slips_are_the_plain_models_bit_for_bit():
    lat = _lattice(4.0)
    run = TimeRun(lat, omega=0.01, ageing=Ageing(0.0, 600.0), slip_angle=ANGLE, seed=7,
                  transient=200)
    ends = run.advance(3000)
    plain = model.simulate_point(lat, slips=3000, transient=200, batches=2, seed=7)
    counts = np.bincount(ends, minlength=lat.n_r)
    assert np.array_equal(counts / 3000, plain.end_distribution)


def test_ageing_and_drive_are_validated():
    with pytest.raises(InputError):
        Ageing(-0.1, 10.0)
    with pytest.raises(InputError):
        Ageing(0.1, 0.0)
    with pytest.raises(InputError):
        TimeRun(_lattice(4.0), omega=0.0, ageing=Ageing(0.1, 1.0), slip_angle=ANGLE, seed=1,
                transient=0)


def _windows(ends, n_r, per_window=99):
    n_w = ends.size // per_window
    counts = np.array([np.bincount(ends[k * per_window:(k + 1) * per_window], minlength=n_r)
                       for k in range(n_w)])
    return profile_from_counts(counts)


def _asymmetric(omega, slips, seed, rate=0.1):
    lat = _lattice()
    run = TimeRun(lat, omega=omega, ageing=Ageing(rate, 600.0), slip_angle=ANGLE, seed=seed,
                  transient=1000)
    ends = run.advance(slips)
    inner, outer = sw.zone_weights(lat.r, _windows(ends, lat.n_r), 57.0, 99.0, 6.0)
    return sw.asymmetric_fraction(sw.classify(inner, outer, 0.2)), ends, lat


@pytest.mark.slow
def test_fast_driving_is_the_plain_model_and_slow_driving_localises():
    """At 0.1 rad/s the long-time profile equals the plain model's within batch-means
    errors (both runs cut into 10 batches; the band's route is correlated over ~10^3
    slips, so batches of 4000); far below Omega_c the windows lock at one wall."""
    lat = _lattice()
    _, fast, _ = _asymmetric(0.1, 40000, seed=1)
    _, plain, _ = _asymmetric(0.1, 40000, seed=2, rate=0.0)
    mid = np.argmin(np.abs(lat.r - 78.0))

    def batches(ends):
        per = ends.reshape(10, -1)
        prof = profile_from_counts(np.array([np.bincount(b, minlength=lat.n_r) for b in per]))
        return prof[:, mid].mean(), prof[:, mid].std(ddof=1) / np.sqrt(10)

    (a, ea), (b, eb) = batches(fast), batches(plain)
    assert abs(a - b) < 3 * np.hypot(ea, eb), (a, ea, b, eb)
    slow, _, _ = _asymmetric(0.0005, 40000, seed=3)
    plain_fraction, _, _ = _asymmetric(0.1, 40000, seed=2, rate=0.0)
    assert slow > 0.95 and plain_fraction < 0.7, (slow, plain_fraction)


def test_zone_weights_and_states_of_known_profiles():
    r = np.linspace(58, 98, 41)
    both = np.where(r < 62, 1.0, np.where(r > 94, 0.0, 0.5))
    inner_only = np.where(r < 62, 1.0 - (r - 58) / 4, 0.0)
    outer_only = np.where(r > 94, 1.0 - (r - 94) / 4, 1.0)
    bulk = np.clip((90 - r) / 20, 0, 1) * 0 + np.where(r < 78, 1.0, 0.0)
    rows = np.array([both, inner_only, outer_only, bulk, np.full_like(r, np.nan)])
    inner, outer = sw.zone_weights(r, rows, 57.0, 99.0, 6.0)
    assert np.allclose(inner[:4], [0.5, 1.0, 0.0, 0.0])
    assert np.allclose(outer[:4], [0.5, 0.0, 1.0, 0.0])
    state = sw.classify(inner, outer, 0.2)
    assert state.tolist() == [sw.BOTH, sw.INNER, sw.OUTER, sw.OTHER, sw.OTHER]
    # rings lost near the outer reading point: that drop is unread, never extrapolated,
    # and the window's state is unknown rather than "inner only"
    lost = both.copy()
    lost[(r > 85) & (r < 98)] = np.nan  # nearest measured rings 8 and 5 mm from 93
    i_lost, o_lost = sw.zone_weights(r, lost, 57.0, 99.0, 6.0)
    assert i_lost[0] == pytest.approx(0.5) and np.isnan(o_lost[0])
    assert sw.classify(i_lost, o_lost, 0.2).tolist() == [sw.OTHER]


def _classic_cfg(*pairs):
    from granflow.config import load

    return load(None, ("cell.r_inner=0", "cell.r_outer=105", "cell.r_split=85", *pairs))


def test_classic_cell_windows_are_dome_or_split_zone():
    cfg = _classic_cfg()
    assert sw.zone_names(0.0, 85.0, 105.0) == ("dome", "split zone")
    assert sw.zone_names(57.0, 99.0, 99.0) == ("inner wall zone", "outer wall zone")
    assert sw.zone_names(30.0, 85.0, 105.0) == ("inner wall zone", "split zone")
    r = np.arange(1.0, 105.0, 2.0)
    surface = np.where(r < 70, 1.0, 0.0)  # every band on the surface at 70 mm
    dome = np.zeros_like(r)  # every band closed below it: the surface at rest
    half = 0.5 * surface
    wall = np.where(r < 100, 1.0, 0.0)  # bands up the outer wall: not the split's zone
    inner, split, state = drives.classify_windows(r, np.array([surface, dome, half, wall]), cfg)
    assert np.allclose(inner, [0, 1, 0.5, 0]) and np.allclose(split, [1, 0, 0.5, 0])
    assert state.tolist() == [sw.OUTER, sw.INNER, sw.BOTH, sw.OTHER]


def test_window_profiles_count_the_domes():
    cfg = _classic_cfg("model.cell_size=4")
    lat = drives.drive_lattice(cfg)
    assert lat.n_ends == lat.n_r + 1
    ends = np.array([lat.n_r, lat.n_r, 3, lat.n_r - 1])  # two domes, two surface bands
    prof = drives._window_profiles(ends, 4, lat)
    expected = profile_from_counts(np.bincount([3, lat.n_r - 1], minlength=lat.n_r), 2.0)
    assert prof.shape == (1, lat.n_r) and np.array_equal(prof[0], expected)
    assert prof[0, 0] == pytest.approx(0.5)  # the domes leave half the bands' surface at rest


@pytest.mark.parametrize("height, zone", [(30, sw.OUTER), (84, sw.INNER)])
def test_classic_cell_dynamics_through_the_cli(tmp_path, height, zone):
    """A shallow classic cell keeps its surface zone off the split, a deep one its dome
    (docs/classic-cell.md: half the bands close at 0.77 R_s, 98 % at 0.99 R_s)."""
    out = tmp_path / "dyn"
    cell = ["--set", "cell.r_inner=0", "--set", "cell.r_outer=105", "--set", "cell.r_split=85"]
    result = invoke("dynamics", "-o", out, *QUICK, *cell, "--set", "dynamics.mu_rel=1",
                    "--set", f"dynamics.fill_height={height}", "--set", "model.cell_size=4",
                    "--set", "dynamics.omega=[0.1, 0.002]")
    assert result.exit_code == 0, result.output
    with h5py.File(out / "dynamics.h5") as f:
        assert f["r"].shape == (26,)
        for k in ("0", "1"):
            g = f[f"series/{k}"]
            state = g["state"][()]
            assert np.mean(state == zone) > 0.9
            total = g["inner_weight"][()] + g["outer_weight"][()]
            assert np.all(total <= 1 + 1e-12)
        assert "dome" in f["series/0/inner_weight"].attrs["long_name"]
        # one slip turns the disc by d_bulk / R_s = 2/85 rad: a 2-rad window is 85 slips,
        # and 4 turns are 13 whole windows
        assert f.attrs["slips"][0] == 13 * 85
        assert f["run_seconds"][0] == pytest.approx(13 * 2 / 0.1)
    assert (out / "dynamics.png").exists()


def test_switch_times_need_the_new_state_to_persist():
    t = np.arange(20) * 10.0 + 5.0
    code = {"i": sw.INNER, "o": sw.OUTER, "b": sw.BOTH}
    state = np.array([code[c] for c in "iiibooooiooobbiiiiii"])
    assert sw.switch_times(t, state, persist=3).tolist() == [0.5 * (25 + 45),
                                                             0.5 * (115 + 145)]
    # without persistence the one-window excursion to I counts twice
    assert len(sw.switch_times(t, state, persist=1)) == 4
    assert sw.switch_times(t, np.full(20, sw.BOTH)).size == 0


def test_dwell_statistics_of_exponential_and_regular_switching():
    rng = np.random.default_rng(4)
    n = 400
    times = np.cumsum(rng.exponential(50.0, n + 1))
    st = sw.dwell_statistics(times, seed=1)
    assert st.switches == n + 1 and st.dwell_times.size == n
    assert abs(st.mean - 50.0) < 3 * st.err and abs(st.err - 50 / np.sqrt(n)) < 0.5
    assert abs(st.cv - 1.0) < 0.15 and st.exponential_p > 0.01
    regular = sw.dwell_statistics(np.arange(12) * 30.0)
    assert regular.mean == pytest.approx(30.0) and regular.err == pytest.approx(0.0)
    assert regular.exponential_p < 0.01 or np.isnan(regular.exponential_p)
    assert np.isnan(sw.dwell_statistics(np.array([5.0])).mean)


def test_critical_drive_interpolates_the_crossing():
    w = np.array([0.001, 0.002, 0.004, 0.008])
    f = np.array([1.0, 0.9, 0.6, 0.45])
    # level (1 + 0.4) / 2 = 0.7 lies two thirds of the way from 0.9 to 0.6 in log omega
    assert sw.critical_drive(w, f, 0.4) == pytest.approx(0.002 * 2 ** (2 / 3))
    assert np.isnan(sw.critical_drive(w, np.full(4, 0.4), 0.4))


def test_dynamics_cli_writes_the_contract(tmp_path):
    out = tmp_path / "dyn"
    result = invoke("dynamics", "-o", out, *QUICK, "--set", "dynamics.omega=[0.1, 0.002]",
                    "--set", "model.cell_size=4")
    assert result.exit_code == 0, result.output
    with h5py.File(out / "dynamics.h5") as f:
        assert f["omega_drive"][()].tolist() == [0.1, 0.002]
        for name in ("asymmetric_fraction", "switches", "dwell_time", "dwell_time_err"):
            assert f[name].shape == (2,) and "units" in f[name].attrs
        n_r = f["r"].shape[0]
        assert f["mean_omega_norm"].shape == (2, n_r) and f["plain_omega_norm"].shape == (n_r,)
        assert "omega_c" in f.attrs
        for k in ("0", "1"):
            g = f[f"series/{k}"]
            assert g["omega_norm"].shape == (g["t"].shape[0], n_r)
            assert set(np.unique(g["state"][()])) <= {0, 1, 2, 3}
        # the slower drive covers the same rotation in 50 times the time
        assert f["series/1/t"][-1] == pytest.approx(50 * f["series/0/t"][-1])
    assert (out / "dynamics.png").exists()


@pytest.mark.parametrize("args, message", [
    (["--set", "dynamics.omega=[0.01, -0.002]"], "dynamics.omega"),
    (["--set", "dynamics.omega=[]"], "at least one drive"),
    (["--set", "dynamics.window=30"], "longer than the run"),
])
def test_dynamics_bad_config_is_one_line(tmp_path, args, message):
    result = invoke("dynamics", "-o", tmp_path / "o", *QUICK, *args)
    assert result.exit_code == 2 and message in result.output
    assert not (tmp_path / "o" / "dynamics.h5").exists()


def test_dynamics_refuses_a_piv_result_without_series(tmp_path, default_piv):
    result = invoke("dynamics", default_piv, "-o", tmp_path / "o", "-q")
    assert result.exit_code == 2 and "piv.series_window" in result.output


@pytest.fixture(scope="module")
def default_piv(tmp_path_factory):
    """A piv.h5 of a short recording without a time series."""
    d = tmp_path_factory.mktemp("piv")
    for args in (["synth", "-o", d / "s", "--set", "synth.frames=8", "--set",
                  "camera.mm_per_px=0.4", "-q"],
                 ["piv", d / "s" / "frames.h5", "-o", d / "p", "--set",
                  "camera.mm_per_px=0.4", "-q"]):
        assert invoke(*args).exit_code == 0
    return d / "p" / "piv.h5"


@pytest.mark.usefixtures("lean_stages")  # its figures: the CLI contract tests above
@pytest.mark.slow
def test_a_switching_recording_is_recovered(tmp_path):
    """The model's series at 0.01 rad/s rendered as a time lapse (0.2 fps, 40 frames per
    200-s window), measured by PIV in series windows of 40 frames and classified: every
    switch of the model within the recording is found within one window, and no other."""
    dyn, scene, piv, meas = (tmp_path / n for n in ("dyn", "scene", "piv", "meas"))
    assert invoke("dynamics", "-o", dyn, "-q", "--set", "dynamics.omega=[0.01]", "--set",
                  "dynamics.turns=30", "--set", "dynamics.max_turns=30").exit_code == 0
    common = ["--set", "cell.omega=0.01", "--set", "camera.mm_per_px=0.4", "-q"]
    assert invoke("synth", "-o", scene, *common, "--set", f"synth.profile={dyn}/dynamics.h5",
                  "--set", "camera.fps=0.2", "--set", "synth.frames=800").exit_code == 0
    assert invoke("piv", scene / "frames.h5", "-o", piv, *common,
                  "--set", "piv.series_window=40").exit_code == 0
    assert invoke("dynamics", piv / "piv.h5", "-o", meas, "-q").exit_code == 0
    span = 800 / 0.2
    with h5py.File(dyn / "dynamics.h5") as f:
        t, state = f["series/0/t"][()], f["series/0/state"][()]
        window = t[1] - t[0]
    # the model's switches as the recording can show them: confirmed within its span
    truth = sw.switch_times(t[t < span], state[t < span], persist=3)
    with h5py.File(meas / "dynamics.h5") as f:
        found = f["series/0/switch_times"][()]
        assert f.attrs["source"].startswith("measurement")
    assert truth.size >= 1
    assert found.size == truth.size, (truth, found)
    assert np.all(np.abs(found - truth) <= window), (truth, found)


def test_dynamics_results_do_not_depend_on_the_thread_count(tmp_path):
    outs = []
    for threads in (1, 2):
        out = tmp_path / f"t{threads}"
        assert invoke("dynamics", "-o", out, *QUICK, "--set", "model.cell_size=4", "--set",
                      f"run.threads={threads}").exit_code == 0
        outs.append(h5py.File(out / "dynamics.h5"))
    a, b = outs
    for name in ("asymmetric_fraction", "dwell_time", "mean_omega_norm", "series/2/state"):
        assert np.array_equal(a[name][()], b[name][()], equal_nan=True), name

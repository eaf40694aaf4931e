"""Bad values at the edges of a run are refused before anything is simulated (issue 18).

Each case: exit code 2, one line on stderr naming the file and the key, nothing simulated
(the simulators are replaced by ones that fail the test) and no output folder. The bounds
themselves are checked against the arithmetic they come from: float64's range, Jury's test
on a unit mass's tick, the tick grid of a run.
"""

import importlib
import json
import math
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from wam_mic import InputError
from wam_mic._validate import DBL_EPS, DBL_MIN, SEED_MAX
from wam_mic.assets import resolve_path
from wam_mic.cli import main
from wam_mic.demos import format as demo_format
from wam_mic.demos.format import demonstration_duration, load_demonstration
from wam_mic.experiments import load_scenario
from wam_mic.experiments.runner import MAX_TICKS, played_back, run
from wam_mic.experiments.scenario import (
    NAME_MAX_BYTES,
    check_timing,
    known_duration,
    lambda_R_min_for_tick,
    run_duration,
)
from wam_mic.gains.lqr import LQRSolver
from wam_mic.learning.gp import GaussianProcess
from wam_mic.learning.hyperparameters import LENGTH_SCALE_RANGE
from wam_mic.policy.command import ImpedanceCommand
from wam_mic.policy.parameters import GMRParameters, UncertaintyAwareParameters, lambda_R_min
from wam_mic.sim.playback import HandPlayback
from wam_mic.sim.pointmass import simulate_pointmass

DEMO = "bundled:data/transport_demo_0.npz"


def base(**changes) -> dict:
    """A 3 s unit-mass transport: the bundled first demonstration, no baseline."""
    table = {
        "seed": 0,
        "duration": 3.0,
        "plant": {"kind": "pointmass", "dt": 0.001},
        "policy": {"kind": "gp"},
        "demonstrations": {"files": [DEMO], "gp_uses": 1, "playback": 0},
        "uncertainty": {"origin": [0.9162, 0.1053, -0.1760], "compare_baseline": False},
    }
    for key, value in changes.items():
        node = table
        *parents, last = key.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        if value is None:
            node.pop(last, None)
        else:
            node[last] = value
    return table


@pytest.fixture
def no_simulation(monkeypatch):
    """Make any simulation fail the test: whatever is refused, is refused before it."""

    def simulated(*args, **kwargs):
        raise AssertionError("simulated")

    import wam_mic.experiments.runner as run_module

    monkeypatch.setattr(run_module, "simulate_pointmass", simulated)
    monkeypatch.setattr(importlib.import_module("wam_mic.sim.loop"), "simulate_arm", simulated)


def refused(tmp_path, capsys, table: dict, *args: str, key: str, name="s", file=True) -> str:
    """Run the scenario ``table`` through the CLI with ``args``; assert exit 2, one line
    naming ``key`` (and, if ``file``, the scenario's file), no output folder; return the
    line."""
    path = tmp_path / f"{name}.toml"
    path.write_text(tomli_w.dumps(table))
    argv = ["run", str(path)]
    out = tmp_path / "out"
    argv += [*args, "--out", str(out), "--no-figures", "--no-recording"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("wam-mic: error: "), err
    assert key in err, err
    if file:
        assert f"{name}.toml: " in err, err
    assert not out.exists()
    return err


# -- 1. seeds ---------------------------------------------------------------------------------


def test_negative_seeds_are_refused_naming_the_flag_or_the_key(tmp_path, capsys, no_simulation):
    refused(tmp_path, capsys, base(), "--seed", "-1", key="--seed: must be an integer", file=False)
    refused(tmp_path, capsys, base(seed=-5), key="seed: must be an integer from 0 to 2**63 - 1")
    refused(tmp_path, capsys, base(), "--seed", str(2**63), key="--seed", file=False)
    with pytest.raises(InputError, match="seed"):
        run(load_scenario(_write(tmp_path, base())), seed=-1)


def test_the_largest_seed_is_toml_s_largest_integer_and_is_accepted(tmp_path):
    # TOML 1.0: integers are 64-bit signed; a run's scenario.toml records its seed.
    assert SEED_MAX == np.iinfo(np.int64).max
    assert load_scenario(_write(tmp_path, base(seed=SEED_MAX))).seed == SEED_MAX
    np.random.SeedSequence(SEED_MAX)  # what a run's random streams come from takes it


# -- 2. demonstration files that are not what they are called ---------------------------------


def test_a_npy_renamed_npz_and_a_binary_csv_name_the_file(tmp_path, capsys, no_simulation):
    np.save(tmp_path / "array.npy", np.zeros((10, 3)))
    (tmp_path / "array.npy").rename(tmp_path / "renamed.npz")
    (tmp_path / "binary.csv").write_bytes(bytes(range(128, 256)) * 8)
    for file, reason in (("renamed.npz", "a single .npy array"), ("binary.csv", "not a UTF-8")):
        err = refused(
            tmp_path,
            capsys,
            base(**{"demonstrations.files": [str(tmp_path / file)]}),
            key=reason,
            file=False,
        )
        assert f"{tmp_path / file}: " in err
        with pytest.raises(InputError, match=rf"{file}: .*{reason}"):
            load_demonstration(tmp_path / file)


# -- 3. lambda_R and length_scale at the ends of float64 --------------------------------------


def test_lambda_R_and_length_scale_of_1e_300_are_refused_at_load(tmp_path, capsys, no_simulation):
    err = refused(tmp_path, capsys, base(**{"policy.lambda_R": 1e-300}), key="policy.lambda_R")
    assert "2.5e-10" in err  # lambda_E / (signal_variance (sqrt(1 + 4 / dt^2) - 1)^2)
    err = refused(
        tmp_path, capsys, base(**{"policy.length_scale": 1e-300}), key="policy.length_scale"
    )
    assert "1.49e-154" in err and "1.34e+154" in err
    # The WAM with unit-mass compensation too, and the baseline compared (the LinAlgError).
    wam = base(**{"plant.kind": "wam", "uncertainty.compare_baseline": True})
    refused(tmp_path, capsys, {**wam, "policy": {"lambda_R": 1e-300}}, key="policy.lambda_R")


def test_the_length_scale_bounds_are_where_its_square_stops_being_a_normal_double():
    low, high = LENGTH_SCALE_RANGE
    assert low * low >= DBL_MIN and math.nextafter(low, 0) ** 2 < DBL_MIN
    assert math.isfinite(high * high)
    with pytest.raises(OverflowError):
        math.nextafter(high, math.inf) ** 2  # what the kernel's length_scale**2 raised
    assert 1e-300 * 1e-300 == 0.0  # so the kernel was 0 / 0 at zero distance: NaN
    X = np.random.default_rng(0).normal(size=(20, 3))
    for length_scale in (low, high):
        for method in ("exact", "low_rank"):
            gp = GaussianProcess(length_scale, 0.1, 1e-3, method=method)
            gp.fit(X, X[:, :2])
            mean, variance = gp.predict(X + 0.01)
            assert np.all(np.isfinite(mean)) and np.all((variance > 0) & (variance <= 0.1))
    for bad in (math.nextafter(low, 0), math.nextafter(high, math.inf), 1e-300):
        with pytest.raises(InputError, match="length_scale"):
            GaussianProcess(length_scale=bad)


def test_the_parameter_classes_refuse_the_values_whose_gains_overflow():
    with pytest.raises(InputError, match="lambda_R"):
        UncertaintyAwareParameters(lambda_R=1e-300)
    with pytest.raises(InputError, match="length_scale"):
        UncertaintyAwareParameters(length_scale=1e-300)
    with pytest.raises(InputError, match="signal_variance"):
        UncertaintyAwareParameters(signal_variance=1e-300)
    with pytest.raises(InputError, match="noise_variance"):
        UncertaintyAwareParameters(noise_variance=1e-300)
    with pytest.raises(InputError, match="reg_covar"):
        GMRParameters(reg_covar=1e-310)
    # The bound: the squared stiffness at the variance floor and at rest, q E / lambda_R, is
    # finite just above it and overflows just below it.
    least = lambda_R_min(1e-4, 0.1)
    q_max = 1.0 / (1e-12 * 0.1)
    assert math.isfinite(q_max / (least * 1.01 / 1e-4))
    assert math.isinf(q_max / (least * 0.99 / 1e-4))
    UncertaintyAwareParameters(lambda_R=least * 1.01)


def test_a_noise_below_round_off_of_the_signal_variance_is_refused():
    # Below eps * signal_variance the noise vanishes from the diagonal: s2 + n == s2.
    assert 1.0 + 0.4 * DBL_EPS == 1.0
    with pytest.raises(InputError, match="noise_variance"):
        GaussianProcess(1.0, 1.0, 0.4 * DBL_EPS)
    # Just above, a kernel matrix closer to singular than the noise still fails its Cholesky
    # factorisation: an InputError naming noise_variance, not numpy's LinAlgError.
    X = np.linspace(0.0, 1e-3, 50)[:, None] * np.ones((1, 3))
    with pytest.raises(InputError, match="noise_variance: the training covariance"):
        GaussianProcess(1.0, 1.0, 3e-16).fit(X, np.zeros((50, 2)))


def test_a_riccati_equation_float64_cannot_resolve_is_an_input_error():
    # Q = I, R = 1e-20 I: closed-loop poles at -1 and -1e10 per axis, too far apart for the
    # Schur and QZ solvers (scipy raised LinAlgError).
    with pytest.raises(InputError, match="Q, R: no stabilising Riccati solution"):
        LQRSolver(1e-20 * np.eye(3)).gains(np.eye(6))


class _Constant:
    """A policy commanding the same per-axis gains everywhere, x_des = 0 at rest."""

    def __init__(self, k_P: float, k_V: float) -> None:
        self.k_P, self.k_V = k_P, k_V

    def __call__(self, hand):
        n = len(hand)
        return ImpedanceCommand(
            x_des=np.zeros((n, 3)),
            xd_des=np.zeros((n, 3)),
            K_P=np.broadcast_to(self.k_P * np.eye(3), (n, 3, 3)).copy(),
            K_V=np.broadcast_to(self.k_V * np.eye(3), (n, 3, 3)).copy(),
            variance=np.ones((n, 6)),
            energy=np.ones((n, 3)),
        )


@pytest.mark.parametrize("factor, stable", [(1.05, True), (0.95, False)])
def test_the_tick_bound_on_lambda_R_is_where_the_unit_mass_diverges(factor, stable):
    """Around lambda_R_min_for_tick, the far-field gains k = sqrt(lambda_E / (s2 lambda_R)),
    k_V = sqrt(k^2 + 2 k) drive the simulated unit mass: above the bound (k_V dt just under
    2) it stays bounded and decays, below it it grows every tick."""
    dt, lambda_E, s2 = 1e-3, 1e-4, 0.1
    lambda_R = factor * lambda_R_min_for_tick(lambda_E, s2, dt)
    k = math.sqrt(lambda_E / (s2 * lambda_R))
    k_V = math.sqrt(k * k + 2 * k)
    assert (k_V * dt < 2.0) == stable
    with np.errstate(all="ignore"):
        log = simulate_pointmass(
            _Constant(k, k_V), HandPlayback.held(np.zeros(3), 2.0), dt=dt, x0=[0.01, 0.0, 0.0]
        )
    size = np.abs(log.x[:, 0])
    if stable:
        assert size.max() < 0.02 and size[-1] < 0.01  # bounded, and decaying
    else:
        assert not size[-1] < 1e6  # grown by 1e8 or overflowed


def test_gains_the_data_make_unstable_on_the_tick_are_refused_before_simulating(
    tmp_path, capsys, no_simulation
):
    # lambda_R = 1e-9 passes the data-free bound (2.5e-10) but the demonstrated path's
    # variance and speed make the damping 1e6 1/s, past 2 / dt = 2000 1/s.
    err = refused(tmp_path, capsys, base(**{"policy.lambda_R": 1e-9}), key="policy.lambda_R")
    assert "2 / plant.dt" in err


# -- 4. --rate above the tick rate ------------------------------------------------------------


@pytest.mark.parametrize("rate", ["1e300", "1e9", "1000.5", "0", "nan"])
def test_a_recording_rate_above_the_tick_rate_is_refused(tmp_path, capsys, no_simulation, rate):
    err = refused(tmp_path, capsys, base(), "--rate", rate, key="--rate", file=False)
    assert "1 / plant.dt = 1000 Hz" in err


def test_the_tick_rate_itself_is_a_valid_recording_rate(tmp_path, capsys):
    path = _write(tmp_path, base(duration=0.05))
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--rate", "1000"]) == 0


# -- 5. no probe distance ---------------------------------------------------------------------


def test_no_probe_distance_is_refused_at_load(tmp_path, capsys, no_simulation):
    refused(tmp_path, capsys, base(**{"uncertainty.distances": []}), key="uncertainty.distances")


# -- 6. pulses and tracker faults against the run's end ---------------------------------------


def _pulse(start, duration, force=(-2000.0, 0.0, 0.0)):
    return [{"start": start, "duration": duration, "force": list(force)}]


def test_a_pulse_at_the_run_s_end_or_cut_by_it_is_refused(tmp_path, capsys, no_simulation):
    # The case: reported "max deviation 0.0 mm" and exit 0.
    err = refused(tmp_path, capsys, base(perturbations=_pulse(3.0, 0.5)), key="perturbations[0]")
    assert "acts on nothing the plant responds to" in err
    err = refused(tmp_path, capsys, base(perturbations=_pulse(2.8, 0.5)), key="perturbations[0]")
    assert "3.3 s" in err and "cut" in err
    # Between two ticks: [1.0002, 1.0005) s holds none of 1 ms.
    err = refused(
        tmp_path, capsys, base(perturbations=_pulse(1.0002, 0.0003)), key="perturbations[0]"
    )
    assert "holds no tick" in err
    err = refused(
        tmp_path,
        capsys,
        base(sensor={"dropouts": [{"start": 3.0, "duration": 1.0}]}),
        key="sensor.dropouts[0]",
    )
    refused(
        tmp_path,
        capsys,
        base(sensor={"outliers": [{"time": 3.0, "offset": [0.1, 0.0, 0.0]}]}),
        key="sensor.outliers[0].time",
    )


def test_a_pulse_ending_at_the_run_s_end_and_a_dropout_past_it_are_valid(tmp_path):
    table = base(
        perturbations=_pulse(2.95, 0.05), sensor={"dropouts": [{"start": 2.5, "duration": 9.0}]}
    )
    scenario = load_scenario(_write(tmp_path, table))
    # All 50 ticks of the pulse, 2950 .. 2999, act (the force of tick n moves tick n + 1).
    ticks = np.arange(round(3.0 / 0.001) + 1) * 0.001
    acting = np.flatnonzero(scenario.perturbations[0].pulse().active(ticks))
    assert acting.tolist() == list(range(2950, 3000))


def test_a_sweep_whose_duration_cuts_a_pulse_is_invalid_in_a_dry_run(tmp_path, capsys):
    (tmp_path / "base.toml").write_text(tomli_w.dumps(base(perturbations=_pulse(1.5, 0.05))))
    (tmp_path / "cut.toml").write_text(
        'base = "base.toml"\n\n[[axis]]\nkey = "duration"\nvalues = [3.0, 1.52]\n'
    )
    code = main(["sweep", str(tmp_path / "cut.toml"), "--dry-run", "--out", str(tmp_path / "o")])
    assert code == 2
    err = capsys.readouterr().err
    assert "variant 1 (duration=1.52)" in err and "perturbations[0]" in err and "cut" in err


def test_a_sweep_that_pushes_after_the_demonstration_s_end_is_invalid_in_a_dry_run(
    tmp_path, capsys
):
    """No ``duration``: the run lasts as the demonstration (8.0 s); a pulse-start axis past it
    is found by the dry run, from the file's time alone."""
    table = base(duration=None, perturbations=_pulse(1.5, 0.05))
    (tmp_path / "base.toml").write_text(tomli_w.dumps(table))
    (tmp_path / "late.toml").write_text(
        'base = "base.toml"\n\n[[axis]]\nkey = "perturbations.0.start"\nvalues = [1.5, 7.99]\n'
    )
    code = main(["sweep", str(tmp_path / "late.toml"), "--dry-run", "--out", str(tmp_path / "o")])
    assert code == 2
    err = capsys.readouterr().err
    assert "variant 1" in err and "perturbations[0]" in err and "cut" in err


def test_a_sweep_whose_repeats_pass_the_largest_seed_is_refused(tmp_path, capsys):
    (tmp_path / "base.toml").write_text(tomli_w.dumps(base(seed=SEED_MAX - 1)))
    (tmp_path / "many.toml").write_text('base = "base.toml"\nrepeats = 3\n')
    code = main(["sweep", str(tmp_path / "many.toml"), "--dry-run", "--out", str(tmp_path / "o")])
    assert code == 2
    assert "repeats" in capsys.readouterr().err


def test_a_pulse_after_the_demonstration_s_end_is_refused_at_run_time(tmp_path, no_simulation):
    """Without ``duration`` the run lasts as the played-back demonstration: known only from
    its file, checked before simulating (and by check_timing with run_duration, cheaply)."""
    scenario = load_scenario(_write(tmp_path, base(duration=None, perturbations=_pulse(7.9, 1.0))))
    assert known_duration(scenario) is None
    length = played_back(load_demonstration(scenario.demonstration_paths()[0])).duration
    path = scenario.demonstration_paths()[0]
    assert run_duration(scenario) == length == demonstration_duration(path)
    assert 7.9 < length < 8.9
    with pytest.raises(InputError, match=r"perturbations\[0\].*cut"):
        check_timing(scenario, run_duration(scenario))
    with pytest.raises(InputError, match=r"perturbations\[0\].*cut"):
        run(scenario)


# -- 7. demonstrations past the memory bound --------------------------------------------------


def _npz_claiming(path, samples: int) -> None:
    """An NPZ whose .npy headers claim ``samples`` samples, with no data behind them."""
    with zipfile.ZipFile(path, "w") as archive:
        for key, shape in (("time", (samples,)), ("hand", (samples, 3))):
            with archive.open(f"{key}.npy", "w") as member:
                np.lib.format.write_array_header_1_0(
                    member, {"descr": "<f8", "fortran_order": False, "shape": shape}
                )
        for key in ("x", "xd"):
            with archive.open(f"{key}.npy", "w") as member:
                np.save(member, np.zeros((2, 3)))


def test_a_demonstration_past_the_sample_bound_is_refused_from_its_headers(
    tmp_path, capsys, no_simulation
):
    assert demo_format.MAX_SAMPLES == MAX_TICKS  # a run's bound (no import: a cycle)
    big = tmp_path / "big.npz"
    _npz_claiming(big, demo_format.MAX_SAMPLES + 1)
    assert big.stat().st_size < 10_000  # the claim alone: refused before reading any data
    table = base(**{"demonstrations.files": [str(big)]})
    err = refused(tmp_path, capsys, table, key="MAX_SAMPLES", file=False)
    assert f"{big}: time: 2,000,001 samples" in err
    sparse = tmp_path / "big.csv"
    with open(sparse, "wb") as stream:  # a sparse file past the CSV bound: no disk used
        stream.truncate(demo_format.CSV_MAX_LINE_BYTES * (demo_format.MAX_SAMPLES + 1) + 1)
    with pytest.raises(InputError, match=r"big\.csv: .* bytes, more than"):
        load_demonstration(sparse)


def test_the_sample_bound_is_inclusive(tmp_path, monkeypatch):
    demo = load_demonstration(_bundled_demo())
    demo.save(tmp_path / "d.npz")
    csv = tmp_path / "d.csv"
    table = np.column_stack([demo.time, demo.hand, demo.x, demo.xd])
    header = ",".join(demo_format.CSV_COLUMNS)
    np.savetxt(csv, table, delimiter=",", header=header, comments="")
    monkeypatch.setattr(demo_format, "MAX_SAMPLES", len(demo))
    for path in (tmp_path / "d.npz", csv):
        assert len(load_demonstration(path)) == len(demo)
    monkeypatch.setattr(demo_format, "MAX_SAMPLES", len(demo) - 1)
    for path in (tmp_path / "d.npz", csv):
        with pytest.raises(InputError, match="MAX_SAMPLES"):
            load_demonstration(path)


# -- 8. the scenario's name is a plain file name ----------------------------------------------


@pytest.mark.parametrize("name", ["", ".", "..", "/abs/path", "a/b", "a\\b", "a\0b", "x" * 239])
def test_a_name_that_is_not_a_plain_file_name_is_refused(
    tmp_path, capsys, monkeypatch, no_simulation, name
):
    monkeypatch.chdir(tmp_path)
    earlier = tmp_path / "runs" / "earlier"
    earlier.mkdir(parents=True)
    (earlier / "summary.json").write_text("{}")
    path = _write(tmp_path, {"name": name, **base()})
    assert main(["run", str(path), "--no-figures", "--no-recording"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and ": name: " in err
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["earlier"]
    assert (earlier / "summary.json").read_text() == "{}"


def test_the_longest_name_runs_into_runs_name(tmp_path, monkeypatch, capsys):
    """NAME_MAX_BYTES leaves the room of the hidden sibling ``.NAME.partial-PID`` within the
    255 bytes a Linux file name may take: the run writes and commits its folder."""
    monkeypatch.chdir(tmp_path)
    name = "x" * NAME_MAX_BYTES
    path = _write(tmp_path, {"name": name, **base(duration=0.05)})
    assert main(["run", str(path), "--no-figures", "--no-recording"]) == 0
    assert (tmp_path / "runs" / name / "summary.json").is_file()


# -- 9. NaN, inf and other values refused at load ---------------------------------------------


@pytest.mark.parametrize(
    "changes, key",
    [
        ({"policy.lambda_R": math.nan}, "policy.lambda_R"),
        ({"duration": math.inf}, "duration"),
        ({"perturbations": _pulse(1.0, 0.1, (math.nan, 0.0, 0.0))}, "perturbations[0].force[0]"),
        ({"uncertainty.origin": [math.inf, 0.0, 0.0]}, "uncertainty.origin[0]"),
        ({"policy.rate": 1e-300}, "policy.rate"),
        ({"plant.dt": 1e-300}, "plant.dt"),
        ({"duration": 1e-300}, "duration"),
        ({"duration": 1e300}, "duration"),
        ({"hand.kind": "hold", "hand.hold_duration": 1e-300}, "hand.hold_duration"),
        ({"uncertainty.direction": [1e300, 1e300, 0.0]}, "uncertainty.direction"),
        ({"uncertainty.direction": [1e-200, 0.0, 0.0]}, "uncertainty.direction"),
        ({"policy.signal_variance": 1e-300}, "policy.signal_variance"),
        ({"policy.lambda_E": 1e300}, "policy.lambda_R"),
        ({"uncertainty.compare_baseline": True, "policy.n_components": 10**6}, "n_components"),
    ],
)
def test_other_bad_values_are_refused_before_simulating(
    tmp_path, capsys, no_simulation, changes, key
):
    refused(tmp_path, capsys, base(**changes), key=key)


def _write(tmp_path, table: dict):
    path = tmp_path / "scenario.toml"
    path.write_text(tomli_w.dumps(table))
    return path


def _bundled_demo():
    return resolve_path(DEMO, Path(__file__).parent)  # bundled: whatever the base


def test_a_run_that_overflows_is_degraded_not_ok(tmp_path, capsys):
    """A push no plant survives (1e300 N on a unit mass): the state stays finite but the
    summary's squares overflow. The run must say it went wrong (exit 3), never "ok"."""
    table = base(duration=1.0)
    table["perturbations"] = [{"start": 0.5, "duration": 0.05, "force": [1e300, 0.0, 0.0]}]
    scenario = tmp_path / "s.toml"
    scenario.write_text(tomli_w.dumps(table))
    out = tmp_path / "out"
    with warnings.catch_warnings(record=True) as shown:
        code = main(["run", str(scenario), "--out", str(out), "--no-recording"])
    assert code == 3
    assert not [w for w in shown if issubclass(w.category, RuntimeWarning)]  # held back

    def not_json(constant):
        raise ValueError(f"{constant} is not JSON")

    # JSON any reader parses: what overflowed is null, not Python's Infinity or NaN
    summary = json.loads((out / "summary.json").read_text(), parse_constant=not_json)
    assert summary["status"] == "degraded"
    assert any("not finite" in reason for reason in summary["status_reasons"])
    assert summary["tracking"]["rms_position_m"]["x1"] is None
    err = capsys.readouterr().err
    assert "run degraded" in err
    # NumPy's overflow warnings summed up in one line, not a screen of them
    assert "numerical warning(s) during the run, the first: overflow encountered" in err
    assert "RuntimeWarning" not in err
    # Each figure is drawn, or said not to be (Matplotlib cannot lay out 1e300 m); no traceback.
    assert "Traceback" not in err
    drawn = {p.name for p in (out / "figures").glob("*.png")}
    for name in ("fig3_positions_velocities.png", "fig4_energy_stiffness_damping.png"):
        assert (name in drawn) != (f"{name} not drawn: the run is degraded" in err), err


def test_summary_json_is_json_with_null_for_what_is_not_finite():
    from wam_mic.experiments.runner import summary_json

    summary = {
        "a": math.inf,
        "b": np.array([1.0, np.nan]),
        "c": np.float64(-math.inf),
        "d": [np.int64(3), True, None, "x", Path("data/x.npz")],
    }
    assert json.loads(summary_json(summary)) == {
        "a": None,
        "b": [1.0, None],
        "c": None,
        "d": [3, True, None, "x", "data/x.npz"],
    }
    with pytest.raises(TypeError, match="not JSON-serialisable: object"):
        summary_json({"e": object()})


def test_status_names_a_non_finite_state_and_a_non_finite_number():
    from wam_mic.experiments.metrics import non_finite_entries, status

    assert status({"tracking": {"rms": 0.002}, "recovery_s": None}) == ("ok", [])
    state, reasons = status({"non_finite_ticks": 12})
    assert state == "degraded" and "12 ticks" in reasons[0]
    summary = {"tracking": {"rms": [0.1, math.inf]}, "gains": {"k": math.nan}}
    assert non_finite_entries(summary) == ["tracking.rms[1]", "gains.k"]
    assert status(summary)[0] == "degraded"
    # A push saturates for its pulse; a law chattering between the limits, nearly always.
    assert status({"limits": {"saturated_fraction": 0.2}}) == ("ok", [])
    state, reasons = status({"limits": {"saturated_fraction": 0.999}})
    assert state == "degraded" and reasons == [
        "torques saturated on 99.9% of the ticks: the arm did not do what the impedance commanded"
    ]


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("big", "expected a number"),
        (float("nan"), "must be finite"),
        (float("inf"), "must be finite"),
        (0.0, "must be > 0"),
        (-1.0, "must be > 0"),
    ],
)
def test_one_positivity_check_for_the_maths_and_the_scene(value, message):
    from wam_mic._validate import positive_scalar
    from wam_mic.sim.scene import SceneConfig

    with pytest.raises(InputError, match=f"^x: {message}"):
        positive_scalar(value, "x")
    with pytest.raises(InputError, match=f"^bag_mass: {message}"):
        SceneConfig(bag_mass=value)
    assert positive_scalar(2, "x") == 2.0


def test_nonnegative_admits_zero_and_refuses_below():
    from wam_mic._validate import nonnegative_scalar

    assert nonnegative_scalar(0, "x") == 0.0
    with pytest.raises(InputError, match=r"^x: must be >= 0"):
        nonnegative_scalar(-1e-300, "x")


def test_read_only_copies_do_not_alias_and_refuse_writes():
    from wam_mic._arrays import frozen

    source = np.arange(3)
    copy = frozen(source, float)
    assert copy.dtype == float and not copy.flags.writeable
    source[0] = 7
    assert copy[0] == 0.0
    with pytest.raises(ValueError):
        copy[1] = 1.0


def test_a_latency_as_long_as_the_run_is_refused(tmp_path, capsys, no_simulation):
    table = base(sensor={"latency": 1e9})
    path = tmp_path / "s.toml"
    path.write_text(tomli_w.dumps(table))
    code = main(["run", str(path), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "sensor.latency" in err[0], err
    assert not (tmp_path / "out").exists()

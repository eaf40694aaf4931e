"""Plug-in policies (``[policy] kind = "python"``): run through ``wam-mic run`` and ``wam-mic
sweep`` from a temporary folder, bad entries exit 2 with one line naming the entry, and
invalid commands at run time fall back and degrade the run."""

import hashlib
import json
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from wam_mic.cli import main
from wam_mic.errors import InputError
from wam_mic.policy import ImpedanceCommand, Policy
from wam_mic.policy.plugin import CheckedPolicy

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

PLUGIN = '''
import numpy as np
from wam_mic.policy import ImpedanceCommand


class Spring:
    """A constant-stiffness spring to the mean demonstrated EE position."""

    def __init__(self, k=40.0, nan_after=None, batch=False):
        self.k, self.nan_after, self.queries = float(k), nan_after, 0
        if batch:
            self.batch = self._batch

    def fit(self, demonstrations):
        self.x0 = np.mean(np.vstack([d.x for d in demonstrations]), axis=0)
        return self

    def _K(self):
        self.queries += 1
        if self.nan_after is not None and self.queries > self.nan_after:
            return np.full((3, 3), np.nan)
        return self.k * np.eye(3)

    def __call__(self, hand):
        # No variance, no energy: they are left out (NaN).
        return ImpedanceCommand(self.x0, np.zeros(3), self._K(), 2 * np.sqrt(self.k) * np.eye(3))

    def _batch(self, hands):
        n = len(hands)
        return ImpedanceCommand(
            np.tile(self.x0, (n, 1)), np.zeros((n, 3)),
            np.stack([self._K() for _ in range(n)]),
            np.tile(2 * np.sqrt(self.k) * np.eye(3), (n, 1, 1)),
        )


class WrongShape(Spring):
    def __call__(self, hand):
        return ImpedanceCommand(self.x0, np.zeros(3), np.eye(2), np.eye(3))


class Pushy(Spring):
    """A negative stiffness: a command that pushes away from x_des."""

    def _K(self):
        return -super()._K()


class Twisted(Spring):
    """A stiffness with a curl: not symmetric, so not a spring."""

    def _K(self):
        return super()._K() + np.array([[0.0, 5.0, 0.0], [-5.0, 0.0, 0.0], [0.0, 0.0, 0.0]])


class Complex(Spring):
    def __call__(self, hand):
        command = super().__call__(hand)
        return ImpedanceCommand(command.x_des + 1j, command.xd_des, command.K_P, command.K_V)


class NoFit:
    def __call__(self, hand):
        raise AssertionError("never called")


not_a_class = 3
'''


def plugin_scenario(folder: Path, entry: str = "plugin.py:Spring", **params) -> Path:
    """``transport_unit_mass`` cut to 1 s, its policy the plug-in ``entry`` written beside it
    in ``folder``."""
    repo = Path(__file__).resolve().parents[1]
    table = tomllib.loads((repo / "scenarios" / "transport_unit_mass.toml").read_text())
    table["duration"] = 1.0
    table["demonstrations"]["files"] = [f"bundled:{f}" for f in table["demonstrations"]["files"]]
    table["policy"].update(kind="python", entry=entry, params=params)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "plugin.py").write_text(textwrap.dedent(PLUGIN))
    path = folder / "plug.toml"
    path.write_text(tomli_w.dumps(table))
    return path


def summary_of(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def spring_force_check(summary: dict, k: float) -> None:
    assert summary["gains"]["max_stiffness"] == {"x1": k, "x2": k, "x3": k}


@pytest.mark.parametrize("batch", [False, True])
def test_a_plugin_from_a_temporary_folder_runs_through_wam_mic_run(tmp_path, capsys, batch):
    scenario = plugin_scenario(tmp_path / "mine", k=40.0, batch=batch)
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--out", str(out), "--no-recording", "--no-figures"]) == 0
    summary = summary_of(out)
    assert summary["status"] == "ok", summary["status_reasons"]
    spring_force_check(summary, 40.0)
    facts = summary["policy_plugin"]
    data = (tmp_path / "mine" / "plugin.py").read_bytes()
    assert facts["entry"] == "plugin.py:Spring" and facts["invalid_commands"] == 0
    assert facts["sha256"] == hashlib.sha256(data).hexdigest()
    assert not Path(facts["file"]).is_absolute()
    # The resolved scenario names the plug-in from its own folder: it runs again from there.
    written = tomllib.loads((out / "scenario.toml").read_text())
    assert (out / written["policy"]["entry"].rpartition(":")[0]).resolve() == (
        tmp_path / "mine" / "plugin.py"
    )
    again = tmp_path / "again"
    assert (
        main(
            [
                "run",
                str(out / "scenario.toml"),
                "--out",
                str(again),
                "--no-recording",
                "--no-figures",
            ]
        )
        == 0
    )
    assert summary_of(again)["tracking"] == summary["tracking"]


def test_the_plugin_spring_matches_its_law_on_the_unit_mass(tmp_path):
    """The unit mass under a spring k to x0 with critical damping: the run's force at every
    tick is K_P (x0 - x) + K_V (0 - xd), the command the plug-in returned."""
    from wam_mic.experiments import load_scenario, run

    result = run(load_scenario(plugin_scenario(tmp_path, k=25.0)))
    log = result.log
    x0 = np.mean(np.vstack([d.x for d in result.demonstrations]), axis=0)
    expected = 25.0 * (x0 - log.x) - 10.0 * log.xd
    np.testing.assert_allclose(log.u, expected, rtol=1e-12, atol=1e-12)
    assert np.all(np.isnan(log.command.variance)) and np.all(np.isnan(log.command.energy))


def test_a_plugin_runs_through_wam_mic_sweep(tmp_path):
    """The sweep's base is the plug-in scenario; one axis varies its params, the other the
    policy's kind: the plug-in's variants read its file from the workers' copies."""
    folder = tmp_path / "mine"
    plugin_scenario(folder)
    (folder / "sweep.toml").write_text(
        'base = "plug.toml"\n'
        '[[axis]]\nkey = "policy.params.k"\nvalues = [20.0, 80.0]\n'
        '[[axis]]\nkey = "policy.kind"\nvalues = ["python", "constant"]\n'
    )
    out = tmp_path / "sweep"
    argv = ["sweep", str(folder / "sweep.toml"), "--out", str(out), "--workers", "2"]
    assert main([*argv, "--no-figures"]) == 0
    summaries = [json.loads(p.read_text()) for p in sorted(out.glob("runs/*/summary.json"))]
    by_kind: dict[str, list] = {}
    for s in summaries:
        assert s["status"] == "ok", s
        by_kind.setdefault(s["parameters"]["policy"]["kind"], []).append(s)
    plugged = sorted(s["gains"]["max_stiffness"]["x1"] for s in by_kind["python"])
    assert plugged == [20.0, 80.0]
    assert all(s["gains"]["max_stiffness"]["x1"] == 200.0 for s in by_kind["constant"])
    for s in by_kind["python"]:  # named as the scenario names it, not the worker's copy
        assert s["policy_plugin"]["entry"] == "plugin.py:Spring"
        assert s["policy_plugin"]["file"] == "plugin.py"
    inputs = [json.loads(p.read_text())["inputs"] for p in out.glob("runs/*/variant.json")]
    assert sum("policy_file" in i for i in inputs) == 2


@pytest.mark.parametrize(
    ("entry", "message"),
    [
        ("missing.py:Spring", "no such file"),
        ("plugin.py:Nope", "plugin.py has no 'Nope'"),
        ("plugin.py:not_a_class", "int object is not callable"),
        ("plugin.py:NoFit", "NoFit does not follow wam_mic.policy.Policy (it has no fit)"),
        ("no_such_package.module:Spring", "no module named 'no_such_package'"),
        ("plugin.py", "is not of the form 'file.py:Name'"),
    ],
)
def test_a_bad_entry_exits_2_with_one_line_naming_it(tmp_path, capsys, entry, message):
    scenario = plugin_scenario(tmp_path, entry=entry)
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert f"policy.entry: {entry!r}" in err and message in err, err
    assert not out.exists()


def test_params_the_constructor_refuses_exit_2_naming_the_entry(tmp_path, capsys):
    scenario = plugin_scenario(tmp_path, stiffness=3.0)
    assert main(["run", str(scenario), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert "'plugin.py:Spring'" in err and "unexpected keyword argument 'stiffness'" in err


@pytest.mark.parametrize(
    ("params", "entry", "first"),
    [
        ({"nan_after": 300}, "plugin.py:Spring", "K_P is not finite"),
        ({"nan_after": 300, "batch": True}, "plugin.py:Spring", "K_P is not finite"),
        ({}, "plugin.py:WrongShape", "K_P has shape (2, 2), expected (3, 3)"),
        ({}, "plugin.py:Pushy", "K_P is not positive semidefinite (an eigenvalue of -40"),
        ({"batch": True}, "plugin.py:Pushy", "row 0: K_P is not positive semidefinite"),
        ({}, "plugin.py:Twisted", "K_P is not symmetric (|K_P - K_P^T| = 10)"),
        ({}, "plugin.py:Complex", "x_des is complex, not real"),
    ],
)
def test_invalid_commands_fall_back_and_degrade_the_run(tmp_path, capsys, params, entry, first):
    scenario = plugin_scenario(tmp_path, entry=entry, **params)
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--out", str(out), "--no-recording", "--no-figures"]) == 3
    summary = summary_of(out)
    assert summary["status"] == "degraded"
    facts = summary["policy_plugin"]
    assert facts["invalid_commands"] > 0 and first in facts["first_invalid"]
    assert any("invalid commands" in r and first in r for r in summary["status_reasons"])
    assert summary["non_finite_ticks"] == 0  # the fallback never lets a NaN through


def test_the_check_replaces_each_invalid_row_by_zero_gains_holding_the_last_valid():
    """A batch with one NaN row: that row alone falls back (zero gains, x_des of the row
    before, xd_des 0); the others pass unchanged."""
    rows = 4

    class Policy4:
        def fit(self, demonstrations):
            return self

        def __call__(self, hand):
            raise AssertionError("the batch is used when present")

        def batch(self, hands):
            K = np.stack([np.eye(3) * (i + 1) for i in range(rows)])
            K[2, 0, 0] = np.inf
            x = np.arange(rows * 3.0).reshape(rows, 3)
            return ImpedanceCommand(x, np.ones((rows, 3)), K, K.copy())

    assert isinstance(Policy4(), Policy)
    checked = CheckedPolicy(Policy4(), hold=np.zeros(3))
    command = checked(np.zeros((rows, 3)))
    assert checked.faults == 1 and "row 2: K_P is not finite" in checked.first_fault
    np.testing.assert_array_equal(command.K_P[2], np.zeros((3, 3)))
    np.testing.assert_array_equal(command.K_V[2], np.zeros((3, 3)))
    np.testing.assert_array_equal(command.x_des[2], [3.0, 4.0, 5.0])
    np.testing.assert_array_equal(command.xd_des[2], np.zeros(3))
    np.testing.assert_array_equal(command.K_P[3], 4 * np.eye(3))
    assert np.all(np.isnan(command.variance)) and command.energy.shape == (rows, 3)


def test_the_gain_check_passes_rounding_and_refuses_what_injects_energy():
    from wam_mic.policy.plugin import GAIN_RTOL, gain_problems

    rng = np.random.default_rng(0)
    A = rng.normal(size=(3, 3))
    spd = 100.0 * (A @ A.T + np.eye(3))
    rounded = spd + 1e-3 * GAIN_RTOL * np.abs(spd).max() * rng.normal(size=(3, 3))
    singular = np.diag([50.0, 0.0, 0.0])  # no stiffness along two axes: minimal intervention
    negative = np.diag([50.0, -1e-3, 0.0])
    curl = spd + np.array([[0.0, 1e-3, 0.0], [-1e-3, 0.0, 0.0], [0.0, 0.0, 0.0]])
    problems = gain_problems(
        np.stack([spd, rounded, singular, np.zeros((3, 3)), negative, curl]), "K"
    )
    assert problems[:4] == [None] * 4
    assert problems[4] is not None and "not positive semidefinite" in problems[4]
    assert problems[5] is not None and "not symmetric" in problems[5]


def test_a_single_commands_gain_check_agrees_with_the_eigenvalues():
    """The per-query check in Python floats (principal minors of the shifted symmetric part)
    against gain_problems' eigenvalues, on random gains on both sides of the boundary."""
    from wam_mic.policy.plugin import _plain_impedance_gain, gain_problems

    rng = np.random.default_rng(5)
    cases = []
    for _ in range(300):
        A = rng.normal(size=(3, 3))
        cases += [
            A @ A.T * 10.0 ** rng.uniform(-3, 3),  # positive semidefinite
            A + A.T,  # symmetric, mostly indefinite
            A,  # not symmetric
            np.diag(rng.uniform(0, 100, 3)) * (rng.uniform(size=3) > 0.5),  # singular
        ]
    verdicts = [problem is None for problem in gain_problems(np.stack(cases), "K")]
    assert [_plain_impedance_gain(K) for K in cases] == verdicts
    assert 0.2 < np.mean(verdicts) < 0.8  # both verdicts are tried


def test_a_command_without_variance_or_energy_has_nan_of_their_shapes():
    one = ImpedanceCommand(np.zeros(3), np.zeros(3), np.eye(3), np.eye(3))
    assert one.variance.shape == (6,) and one.energy.shape == (3,)
    batch = ImpedanceCommand(
        np.zeros((5, 3)), np.zeros((5, 3)), np.zeros((5, 3, 3)), np.zeros((5, 3, 3))
    )
    assert batch.variance.shape == (5, 6) and np.all(np.isnan(batch.energy))


def test_a_module_entrys_package_sources_are_its_sweep_inputs(tmp_path, monkeypatch):
    """A sweep's plan hashes every source of a module entry's package, found without
    importing it: editing any module of the package runs its variants again."""
    from wam_mic.sweeps.executor import plan
    from wam_mic.sweeps.results import input_changes
    from wam_mic.sweeps.spec import load_sweep, resolve

    package = tmp_path / "lib" / "mylab"
    (package / "policies").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "policies" / "__init__.py").write_text("")
    (package / "policies" / "spring.py").write_text(textwrap.dedent(PLUGIN))
    (package / "gains.py").write_text("K = 1.0\n")  # a neighbour the policy might import
    monkeypatch.syspath_prepend(str(tmp_path / "lib"))
    entry = "mylab.policies.spring:Spring"
    folder = tmp_path / "study"
    plugin_scenario(folder, entry=entry)
    (folder / "sweep.toml").write_text(
        'base = "plug.toml"\n[[axis]]\nkey = "policy.params.k"\nvalues = [20.0, 80.0]\n'
    )
    variants = resolve(load_sweep(folder / "sweep.toml"), tmp_path / "out" / "runs")

    def inputs() -> list[dict]:
        return list(plan(variants, tmp_path / "out" / "runs").inputs.values())

    before = inputs()
    assert "mylab" not in sys.modules  # found on sys.path, not imported
    assert [i["policy_module"]["entry"] for i in before] == [entry, entry]
    assert all("policy_file" not in i for i in before)
    (package / "__pycache__").mkdir()
    (package / "__pycache__" / "gains.cpython-311.pyc").write_bytes(b"compiled")
    assert inputs() == before  # compiled caches are not sources
    (package / "gains.py").write_text("K = 2.0\n")
    after = inputs()
    assert [input_changes(b, a) for b, a in zip(before, after, strict=True)] == [
        ["its plug-in policy's module changed"]
    ] * 2
    (package / "gains.py").write_text("K = 1.0\n")
    assert inputs() == before


def test_a_top_level_module_entry_is_hashed_by_its_file(tmp_path, monkeypatch):
    from wam_mic.policy.plugin import module_sha256, module_sources

    (tmp_path / "lone_spring.py").write_text(textwrap.dedent(PLUGIN))
    monkeypatch.syspath_prepend(str(tmp_path))
    assert module_sources("lone_spring:Spring") == [tmp_path / "lone_spring.py"]
    first = module_sha256("lone_spring:Spring")
    (tmp_path / "lone_spring.py").write_text(textwrap.dedent(PLUGIN) + "\n# edited\n")
    assert module_sha256("lone_spring:Spring") != first
    assert module_sources("plugin.py:Spring") == []  # a file entry's file is entry_file's
    with pytest.raises(InputError, match="no module named 'no_such_lab'"):
        module_sha256("no_such_lab.policies:Spring")


@pytest.mark.parametrize("compare", [False, True])
def test_fig7_shows_the_plugins_probed_gains_beside_what_it_is_compared_with(tmp_path, compare):
    """Fig. 7's bars are every probed policy's: the plug-in's alone without the baseline
    comparison (the figure once assumed a GP and failed the run with an IndexError)."""
    from wam_mic.experiments import load_scenario, run
    from wam_mic.review.figures import _probed_policies, write_figures

    path = plugin_scenario(tmp_path / "mine", k=40.0)
    table = tomllib.loads(path.read_text())
    table.setdefault("uncertainty", {})["compare_baseline"] = compare
    path.write_text(tomli_w.dumps(table))
    result = run(load_scenario(path))
    points = result.summary["uncertainty"]["points"]
    labels = [label for _, label, _ in _probed_policies(points)]
    assert labels == (["GP", "GMM", "python"] if compare else ["python"])
    assert all(p["stiffness"]["x2"] == 40.0 for p in points["python"])
    written = write_figures(result, tmp_path / "figures")
    assert "fig7_probe_gains.png" in {p.name for p in written}

"""`otlpp reproduce`: presets, bad input, a tiny run end to end, resume and sharded equality.

One tiny run (module fixture) is shared; the interrupted-and-resumed run and the sharded run
(a subprocess with two host devices and twice the seeds) must give its numbers exactly.
"""

import hashlib
import json
import os
import pathlib
import subprocess
import sys

import jax
import numpy as np
import pytest
import scipy.stats

import surrogate
from otlpp_jax import cli
from otlpp_jax.experiments import config as config_lib
from otlpp_jax.experiments import report, reproduce
from surrogate import calibration

FILES = (
    "config.json",
    "metrics.json",
    "metrics.csv",
    "identification.json",
    "identification.csv",
    "cross_play.json",
    "cross_play.csv",
    "library_training.json",
    "library_training.csv",
    "beliefs.npz",
    "report.md",
    *(f"figures/{name}" for name in report.FIGURES),
)


@pytest.fixture(scope="module")
def tiny():
    return config_lib.resolve("tiny")


@pytest.fixture(scope="module")
def sharded(tmp_path_factory):
    """The tiny run with 4 seeds split over two host devices (2 a device, as many as the
    2-seed run holds on its one device), started in a subprocess (XLA_FLAGS must be set
    before JAX starts) that compiles alongside the in-process run."""
    path = tmp_path_factory.mktemp("sharded") / "run"
    code = (
        "import jax; assert len(jax.devices()) == 2, jax.devices();"
        "from otlpp_jax.experiments import config, reproduce, sharding;"
        "assert sharding.seed_sharding(4).mesh.devices.size == 2;"
        f"reproduce.run(config.resolve('tiny', {{'seeds': 4}}), {str(path)!r}, progress=False)"
    )
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    process = subprocess.Popen([sys.executable, "-c", code], env=env)
    yield process, path
    process.kill()
    process.wait()


@pytest.fixture(scope="module")
def finished(tiny, sharded, tmp_path_factory):
    path = tmp_path_factory.mktemp("tiny") / "run"
    reproduce.run(tiny, path, progress=False)
    return path


def digest(path):
    """Every file under `path` with its bytes' hash (to prove nothing was touched)."""
    return {
        str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(pathlib.Path(path).rglob("*"))
        if p.is_file()
    }


@pytest.mark.parametrize("preset", sorted(config_lib.PRESETS))
def test_every_preset_resolves(preset):
    config = config_lib.resolve(preset)
    assert config.preset == preset
    assert config.learn_timesteps % config.snapshot_every == 0
    assert config.library_timesteps % config.snapshot_every == 0
    assert config_lib.from_json(json.loads(json.dumps(config.to_json()))) == config


def test_paper_preset_has_the_papers_sizes():
    config = config_lib.resolve("paper")
    assert config.dqn.hidden_sizes == (512, 512, 512)
    assert (config.eval_games, config.identify_games, config.eta, config.sigma) == (
        200,
        25,
        0.1,
        4.0,
    )
    assert config.teammates == ("agent2d", "helios", "aut", "gliders", "receptivity")


def test_overrides_from_flags_and_file(tmp_path):
    path = tmp_path / "overrides.json"
    path.write_text(json.dumps({"seeds": 3, "dqn": {"learning_rate": 1e-3}}))
    overrides = config_lib.merge(
        config_lib.load_overrides(path), config_lib.parse_overrides(["dqn.hidden_sizes=[8, 8]"])
    )
    config = config_lib.resolve("demo", overrides)
    assert (config.seeds, config.dqn.learning_rate, config.dqn.hidden_sizes) == (3, 1e-3, (8, 8))
    assert config.dqn.buffer_size == config_lib.resolve("demo").dqn.buffer_size


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--preset", "huge"], "unknown preset 'huge'"),
        (["--teammates", "agent2d,messi"], "unknown: ['messi']"),
        (["--seeds", "0"], "seeds must be >= 1; got 0"),
        (["--set", "eval_games=many"], "eval_games='many' has the wrong type; expected int"),
        (["--set", "dqn.hidden_sizes=64"], "dqn.hidden_sizes=64 has the wrong type"),
        (
            ["--set", "snapshot_every=7"],
            "learn_timesteps=200 must be a multiple of snapshot_every=7",
        ),
        (["--set", "library_timesteps=250"], "library_timesteps=250 must be a multiple"),
        (["--set", "colour=red"], "unknown config keys ['colour']"),
        (["--stop-after", "lunch"], "unknown stage 'lunch' to stop after; valid: library"),
    ],
)
def test_bad_input_fails_before_compiling(args, message, tmp_path, monkeypatch):
    def forbidden(config):
        raise AssertionError("compiled before rejecting bad input")

    monkeypatch.setattr(reproduce, "programs", forbidden)
    with pytest.raises(SystemExit) as error:
        cli.main(["reproduce", "--preset", "tiny", "--out", str(tmp_path / "run"), *args])
    assert message in str(error.value)
    assert not (tmp_path / "run").exists()


def test_a_directory_with_another_run_is_refused_untouched(finished, monkeypatch):
    monkeypatch.setattr(reproduce, "programs", lambda config: pytest.fail("compiled"))
    before = digest(finished)
    for extra in ([], ["--seeds", "3"], ["--seeds", "3", "--resume"]):
        with pytest.raises(SystemExit) as error:
            cli.main(["reproduce", "--preset", "tiny", "--out", str(finished), *extra])
        assert "--force" in str(error.value)
    assert "seeds: 2 -> 3" in str(error.value)
    assert digest(finished) == before


def test_a_foreign_directory_is_never_touched(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    for flag in ([], ["--force"], ["--resume"]):
        with pytest.raises(SystemExit, match="not a run directory"):
            cli.main(["reproduce", "--preset", "tiny", "--out", str(tmp_path), *flag])
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


def test_tiny_run_writes_every_file(finished, tiny):
    for name in FILES:
        assert (finished / name).is_file(), name
    assert (finished / "library").is_dir()
    assert not (finished / "resume").exists()
    metrics = json.loads((finished / "metrics.json").read_text())
    teammates = len(tiny.teammates) + tiny.unseen
    assert len(metrics) == len(reproduce.METHODS) * teammates * tiny.seeds * tiny.num_snapshots
    assert all(0.0 <= r["goal_fraction"] <= 1.0 and r["games"] == tiny.eval_games for r in metrics)
    text = (finished / "report.md").read_text()
    assert "nan" not in text
    for teammate in tiny.teammates:
        assert f"| {teammate} |" in text
    crossed = json.loads((finished / "cross_play.json").read_text())
    references = len(reproduce.REFERENCE_POLICIES)
    assert len(crossed) == len(tiny.teammates) * (len(tiny.teammates) + references)


def test_report_page_is_the_runs_report_with_its_figures_beside_it(finished, tmp_path):
    """`otlpp report RUN --page P`: the report under a line naming the command, each figure
    copied next to the page and linked there; an unfinished run or a bad page is refused
    before anything is written."""
    page = tmp_path / "results.md"
    command = ["report", str(finished), "--page", str(page)]
    cli.main(command)
    text = (finished / "report.md").read_text()
    title, made, body = page.read_text().split("\n\n", 2)
    assert title == text.split("\n", 1)[0]
    assert (
        made
        == f"Generated by `otlpp {' '.join(command)}` from the run directory; do not edit by hand."
    )
    for name in report.FIGURES:
        assert f"](results_{name})" in body
        assert (tmp_path / f"results_{name}").read_bytes() == (
            finished / "figures" / name
        ).read_bytes()
        body = body.replace(f"](results_{name})", f"](figures/{name})")
    assert body == text.split("\n\n", 1)[1]
    unfinished = tmp_path / "unfinished"
    unfinished.mkdir()
    for run, target, message in [
        (unfinished, tmp_path / "other.md", "has no report.md: not a finished run"),
        (finished, tmp_path / "other.txt", "must be a .md file in an existing directory"),
        (finished, tmp_path / "no" / "other.md", "must be a .md file in an existing directory"),
    ]:
        with pytest.raises(SystemExit, match=message):
            cli.main(["report", str(run), "--page", str(target)])
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["results.md", "unfinished", *(f"results_{name}" for name in report.FIGURES)]
    )


def test_performance_page_is_every_figure_of_a_bench_json(tmp_path):
    """`otlpp report bench.json --page P`: a table a benchmark, a row a figure with its
    numbers and baseline, the method under it; a file that is not a bench JSON is refused
    and nothing is written."""
    machine = {
        "date": "2026-12-22T05:00:00+00:00",
        "python": "3.11.7",
        "jax": "0.10.2",
        "backend": "cpu",
        "devices": ["cpu:0"],
        "cpu_count": 2,
        "processor": "x86_64",
        "load_average_at_start": [1.25, 1.0, 1.0],
        "load_average_at_end": [2.5, 1.0, 1.0],
    }
    figures = [
        {
            "benchmark": "bridge_learner_steps",
            "name": f"step_{block}",
            "hidden_sizes": [64, 64],
            "learner_step_us": 399.37 / block,
            "baseline": {"name": "a fixed policy", "step_us": 158.0},
            "method": f"{block} updates a call",
        }
        for block in (1, 8)
    ]
    figures.append(
        {"benchmark": "dqn_updates", "name": "dqn_update_8_seeds", "rate": 12345.6, "target": None}
    )
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps({"machine": machine, "figures": figures}))
    page = tmp_path / "performance.md"
    cli.main(["report", str(bench), "--page", str(page)])
    text = page.read_text()
    assert f"Generated by `otlpp report {bench} --page {page}`" in text
    assert "on 2 cores (x86_64, cpu: cpu:0)" in text and "load average 1.2 at the start" in text
    section = text.split("## bridge_learner_steps\n\n")[1].split("\n\n## ")[0]
    assert section.splitlines()[:4] == [
        "| figure | hidden_sizes | learner_step_us | baseline |",
        "|---|---|---|---|",
        "| step_1 | 64, 64 | 399 | a fixed policy |",
        "| step_8 | 64, 64 | 49.9 | a fixed policy |",
    ]
    assert "- step_8: 8 updates a call" in section
    assert "| dqn_update_8_seeds | 12,346 |  |  |" in text.split("## dqn_updates")[1]
    not_bench = tmp_path / "metrics.json"
    not_bench.write_text("[]")
    with pytest.raises(SystemExit, match="is not a `nox -s bench` JSON"):
        cli.main(["report", str(not_bench), "--page", str(tmp_path / "other.md")])
    assert not (tmp_path / "other.md").exists()


def test_cross_play_scores_the_fixed_reference_policies(finished, tiny):
    """Each reference row is `calibration.outcomes` of that fixed policy with that teammate,
    shown in the report and kept out of the learned matrix and its diagonal check."""
    crossed = json.loads((finished / "cross_play.json").read_text())
    teammates = list(tiny.teammates)
    for policy in reproduce.REFERENCE_POLICIES:
        rows = {r["teammate"]: r for r in crossed if r["policy"] == policy}
        assert sorted(rows) == sorted(teammates)
        mate = teammates[-1]
        expected = calibration.outcomes(
            reproduce.ENV,
            reproduce.as_arrays(surrogate.make(mate)[1]),
            policy,
            num_episodes=tiny.eval_games,
            seed=tiny.seed,
        )
        assert rows[mate]["goal_fraction"] == expected["goal"]
        assert rows[mate]["games"] == tiny.eval_games
    text = (finished / "report.md").read_text()
    assert "| *scripted* |" in text and "| *noop* |" in text
    learned = [r for r in crossed if r["policy"] in teammates]
    matrix = report.cross_matrix(crossed, teammates)
    assert matrix.sum() == pytest.approx(sum(r["goal_fraction"] for r in learned))


def test_jump_start_p_value_is_welchs_t_test():
    """The jump-start's p-value against Welch's two-sided t-test written out by hand."""
    otlpp, scratch = [0.30, 0.35, 0.50], [0.05, 0.40, 0.10, 0.20]
    metrics = [
        {"method": method, "teammate": "aut", "seed": seed, "step": step, "goal_fraction": value}
        for method, values in (("otlpp", otlpp), ("scratch", scratch))
        for seed, value in enumerate(values)
        for step in (0, 10)
    ]
    got_otlpp, got_scratch, p = report.jump_start(metrics, "aut", 0)
    np.testing.assert_array_equal(got_otlpp, otlpp)
    np.testing.assert_array_equal(got_scratch, scratch)
    a, b = np.var(otlpp, ddof=1) / len(otlpp), np.var(scratch, ddof=1) / len(scratch)
    t = (np.mean(otlpp) - np.mean(scratch)) / np.sqrt(a + b)
    df = (a + b) ** 2 / (a**2 / (len(otlpp) - 1) + b**2 / (len(scratch) - 1))
    assert p == pytest.approx(2 * scipy.stats.t.sf(abs(t), df), rel=1e-9)
    assert np.isnan(report.welch_p([0.2, 0.2], [0.2, 0.2]))
    assert np.isnan(report.welch_p([0.3], [0.1, 0.2]))
    # One sample constant (both from-scratch seeds at 1/6): its variance is 0, and the test
    # is the other's one-sample t-test against that value, with no warning.
    varying, constant = [0.3, 0.5, 0.4], [1 / 6, 1 / 6]
    expected = scipy.stats.ttest_1samp(varying, 1 / 6).pvalue
    assert report.welch_p(varying, constant) == pytest.approx(expected, rel=1e-9)
    assert report.welch_p(constant, varying) == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("games, clear", [(100, 1), (1000, 2)])
def test_clear_cross_play_wins_beat_two_binomial_standard_errors(games, clear):
    """Column a: 0.60 vs 0.50 is inside two standard errors over 100 games, outside over 1000;
    column b: 0.80 vs 0.20 is clear either way."""
    values = {("a", "a"): 0.6, ("b", "a"): 0.5, ("a", "b"): 0.2, ("b", "b"): 0.8}
    crossed = [
        {"policy": policy, "teammate": mate, "goal_fraction": value, "games": games}
        for (policy, mate), value in values.items()
    ]
    assert report.diagonal_wins(crossed, ["a", "b"]) == (2, clear)


def test_unseen_teammates_are_valid_random_styles():
    config = config_lib.resolve("tiny", {"unseen": 2})
    mates = reproduce.roster(config)
    unseen = [m for m in mates if not m.in_library]
    assert [m.name for m in unseen] == ["unseen-0", "unseen-1"]
    for mate in unseen:
        surrogate.styles.validate(mate.env_params.style)
    first, second = (np.asarray(jax.tree.leaves(m.env_params.style)) for m in unseen)
    assert not np.allclose(first, second)
    assert [m.name for m in mates if m.in_library] == list(config.teammates)


def test_seed_keys_do_not_depend_on_the_seed_count():
    """Extending a sweep from 2 to 5 seeds keeps the first two seeds' keys."""
    key = jax.random.key(7)
    two, five = (jax.random.key_data(reproduce.per_seed(key, n)) for n in (2, 5))
    np.testing.assert_array_equal(two, five[:2])
    assert len({tuple(k) for k in np.asarray(five).reshape(5, -1).tolist()}) == 5


def test_left_out_teammate_is_never_identified(finished):
    rows = json.loads((finished / "metrics.json").read_text())
    for r in rows:
        if r["method"] == "otlpp" and r["in_library"]:
            assert r["identified"] != r["teammate"]


def test_interrupted_and_resumed_run_matches(finished, tiny, tmp_path):
    path = tmp_path / "run"
    stops = {("library", "entries", 2), ("methods/otlpp", "aut", 1)}

    def interrupt(stage, name, chunks):
        if (stage, name, chunks) in stops:
            stops.discard((stage, name, chunks))
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        reproduce.run(tiny, path, progress=False, on_chunk=interrupt)
    # A run stopped after a stage (the library, for the bridge) continues like any other.
    reproduce.run(tiny, path, resume=True, progress=False, stop_after="library")
    assert (path / "library").is_dir() and not (path / "report.md").exists()
    with pytest.raises(KeyboardInterrupt):
        reproduce.run(tiny, path, resume=True, progress=False, on_chunk=interrupt)
    reproduce.run(tiny, path, resume=True, progress=False, on_chunk=interrupt)
    for name in ("metrics.json", "cross_play.json", "identification.json"):
        assert json.loads((path / name).read_text()) == json.loads((finished / name).read_text())


def test_sharded_run_matches(finished, sharded):
    """Seeds 0 and 1 of a 4-seed run sharded over two devices against the 2-seed run on one
    device (seed keys are `fold_in(key, seed)`, so extending a sweep keeps its seeds).

    The library is trained on one device in both: exactly equal. The rest agree to float32
    rounding, not always to the bit: the partitioned program rounds a few operations
    differently (measured: the same seeds, 2 a device, differ by 1 ulp in a belief after
    about 40 steps, on one device at any seed count they do not), and where the tiny run's
    values are tied (beliefs, an untrained net's Q-values) one ulp flips an argmax and that
    game goes another way (measured: 1 of 25 cross-play cells, 3 of 90 metrics rows).
    """
    process, path = sharded
    assert process.wait(timeout=900) == 0
    name = "library_training.json"
    assert json.loads((path / name).read_text()) == json.loads((finished / name).read_text())
    with np.load(path / "beliefs.npz") as sharded_beliefs, np.load(finished / "beliefs.npz") as one:
        for mate in (file for file in one.files if file != "names"):
            assert sharded_beliefs[mate].shape[0] == 4
            np.testing.assert_allclose(sharded_beliefs[mate][:2], one[mate], rtol=0, atol=1e-6)
    for name, keys in (
        ("cross_play.json", ("policy", "teammate")),
        ("metrics.json", ("method", "teammate", "seed", "snapshot", "step")),
    ):
        rows, reference = (json.loads((p / name).read_text()) for p in (path, finished))
        rows = [r for r in rows if r.get("seed", 0) < 2]
        assert [[r[k] for k in keys] for r in rows] == [[r[k] for k in keys] for r in reference]
        same = sum(r == s for r, s in zip(rows, reference, strict=True))
        assert same >= 0.9 * len(rows), f"{name}: only {same} of {len(rows)} rows agree"

"""`otlpp reproduce-hfo`: the paper's study in real HFO (Sec. 5), a surrogate library carried
to the real teammates.

For each real teammate, PLASTIC-Policy, OTLPP and the from-scratch DQN learn online in real
HFO over seeds, PLASTIC and OTLPP in two library conditions: the teammate's surrogate
counterpart left out (the paper's protocol) and kept in. Every cell (teammate x condition x
method x seed) is a learner run of `hfo_bridge.validate` under `OUT/runs/`: one stream of
trials, snapshot games (the learner as it stands, greedy, learning nothing: the paper's
200-game snapshots) every `snapshot_every` learning episodes, each trial recorded when it
ends, the learner checkpointed every `checkpoint_every` trials, so a killed server or worker
loses nothing and `--resume` continues. `--workers K` runs K cells at once (a server each);
`--ray-address` gives each cell to a Ray task that owns one server for its life. When every
cell is complete, `metrics.json`/`.csv` (a row per cell and snapshot), `report.md` and
`figures/` are written from the run directories alone (`report`).
"""

import csv
import dataclasses
import json
import multiprocessing
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import scipy.stats
from matplotlib.figure import Figure
from tqdm import tqdm

from hfo_bridge import launcher, validate
from hfo_bridge.link import redirect_output, start_failure
from hfo_bridge.validate import RunError
from otlpp_jax import dqn as dqn_lib
from otlpp_jax import library as library_lib
from otlpp_jax.experiments import config as config_lib
from surrogate import fidelity

STUDY = "study.json"
METHODS = ("plastic", "otlpp", "scratch")
CONDITIONS = ("left_out", "kept")  # the counterpart's library entry; scratch uses none
CONDITION_TITLES = {
    "left_out": "Counterpart left out of the library (the paper's protocol)",
    "kept": "Counterpart kept in the library",
}
NO_LIBRARY = "none"
TEAMMATES = tuple(fidelity.COUNTERPARTS)  # the teammates HFO has offline
MAX_WORKER_FAILURES = 3  # a cell's worker deaths in a row, no trial recorded between them
BAD_RUN = 2  # a worker's exit code after a RunError
RAY_NEEDS = ", and --out on a filesystem every node shares"
# The paper's Table 2 (goal fraction averaged over its runs) and the calibration's four-line
# `scripted` rule (1,000 real episodes a teammate, surrogate/data/hfo_reference.json).
PAPER = {"otlpp": {"base": 0.40, "helios": 0.62}, "plastic": {"base": 0.37, "helios": 0.61}}
# The DQN fields a study may set for its learners (`--set dqn.exploration_steps=...`): all
# but the network's shape and freezing, which are the library's.
LIBRARY_FIELDS = ("hidden_sizes", "num_features", "num_actions", "frozen_layers")
LEARNER_FIELDS = tuple(
    f.name for f in dataclasses.fields(dqn_lib.DQNConfig) if f.name not in LIBRARY_FIELDS
)
LABELS = {"plastic": "PLASTIC-Policy", "otlpp": "OTLPP", "scratch": "from scratch"}
COLOURS = {"plastic": "tab:blue", "otlpp": "tab:red", "scratch": "tab:green"}
FIGURE = "learning_curves.png"


@dataclasses.dataclass(frozen=True)
class StudyConfig:
    """One study: its sizes (a preset's, `--set` overrides) and what it plays."""

    preset: str
    teammates: tuple[str, ...] = TEAMMATES
    methods: tuple[str, ...] = METHODS  # a subset plays only those cells (an experiment's)
    conditions: tuple[str, ...] = CONDITIONS  # library conditions of PLASTIC-Policy and OTLPP
    seeds: int = 3
    episodes: int = 200  # learning episodes a cell (OTLPP's identification games included)
    snapshot_every: int = 50  # learning episodes between snapshots
    snapshot_games: int = 30  # greedy games a snapshot (the paper's 200)
    identify_games: int = 25  # OTLPP's PLASTIC phase (the paper's)
    window: int = 50  # learning episodes of the online goal fraction's moving window
    checkpoint_every: int = validate.CHECKPOINT_EVERY  # trials between learner checkpoints
    seed: int = 0
    dqn: dict = dataclasses.field(default_factory=dict)  # LEARNER_FIELDS over the library's

    def __post_init__(self):
        unknown = [t for t in self.teammates if t not in TEAMMATES]
        if unknown or not self.teammates or len(set(self.teammates)) != len(self.teammates):
            raise RunError(
                f"teammates={list(self.teammates)}: need distinct teammates HFO has offline; "
                f"unknown: {unknown}; valid: {list(TEAMMATES)}"
            )
        for name, valid in (("methods", METHODS), ("conditions", CONDITIONS)):
            chosen = list(getattr(self, name))
            unknown = [c for c in chosen if c not in valid]
            repeated = sorted({c for c in chosen if chosen.count(c) > 1})
            if not chosen or unknown or repeated:
                raise RunError(
                    f"{name}={chosen}: need distinct ones of {list(valid)}; unknown: {unknown}, "
                    f"repeated: {repeated}"
                )
        for name in (
            "seeds",
            "episodes",
            "snapshot_every",
            "snapshot_games",
            "identify_games",
            "window",
            "checkpoint_every",
        ):
            if getattr(self, name) < 1:
                raise RunError(f"{name} must be >= 1; got {getattr(self, name)}")
        if self.episodes % self.snapshot_every:
            raise RunError(
                f"episodes={self.episodes} must be a multiple of "
                f"snapshot_every={self.snapshot_every}"
            )
        shape = sorted(set(self.dqn) - set(LEARNER_FIELDS))
        if shape:
            raise RunError(
                f"dqn keys {shape} cannot change for a study (the network is the library's); "
                f"valid: {list(LEARNER_FIELDS)}"
            )
        if self.identify_games >= self.episodes:
            raise RunError(
                f"identify_games={self.identify_games} leaves OTLPP no learning in "
                f"episodes={self.episodes}"
            )

    @property
    def num_snapshots(self):
        return self.episodes // self.snapshot_every + 1


PRESETS = {
    # Every stage and file of a study with real servers in under 5 minutes on 2 cores.
    "hfo-tiny": {
        "seeds": 1,
        "episodes": 4,
        "snapshot_every": 2,
        "snapshot_games": 2,
        "identify_games": 2,
        "window": 2,
        "checkpoint_every": 4,
    },
    # 3 seeds in 75 minutes on 2 cores (2 servers; 2026-12-22, the learner before its NumPy
    # acting), sized from a 1-seed study's rates; exploration set to its ~16k learning steps.
    "hfo-quick": {
        "episodes": 200,
        "snapshot_every": 50,
        "snapshot_games": 30,
        "window": 50,
        "dqn": {"exploration_steps": 10_000},
    },
    # The paper's budget (Sec. 5: 100,000 episodes, 200-game snapshots), for a Ray cluster.
    "hfo-paper": {
        "seeds": 10,
        "episodes": 100_000,
        "snapshot_every": 5_000,
        "snapshot_games": 200,
        "window": 5_000,
        "checkpoint_every": 100,
    },
}


def resolve(preset, overrides=None):
    """The StudyConfig of `preset` with `overrides` (a dict); RunError naming a bad value."""
    if preset not in PRESETS:
        raise RunError(f"unknown preset {preset!r}; valid presets: {sorted(PRESETS)}")
    try:
        values = config_lib.merge(PRESETS[preset], overrides or {})
    except ValueError as error:
        raise RunError(str(error)) from None
    fields = {f.name for f in dataclasses.fields(StudyConfig)} - {"preset"}
    unknown = sorted(set(values) - fields)
    if unknown:
        raise RunError(f"unknown study keys {unknown}; valid keys: {sorted(fields)}")
    try:
        dqn = values.pop("dqn", {})
        typed = config_lib.make_dqn(dqn)  # each field known and of its type
        dqn = {name: getattr(typed, name) for name in dqn}
        values = {k: config_lib.coerce(StudyConfig, k, v) for k, v in values.items()}
    except ValueError as error:
        raise RunError(str(error)) from None
    return StudyConfig(preset=preset, dqn=dqn, **values)


def study_config(study):
    """The StudyConfig a study spec (`study.json`) holds."""
    config = study["config"]
    lists = {
        name: tuple(config[name])
        for name in ("teammates", "methods", "conditions")
        if name in config
    }
    return StudyConfig(**{**config, **lists})


def schedule(config):
    """Each trial's kind in a cell's stream: a snapshot before any learning and after every
    `snapshot_every` learning episodes, `snapshot_games` games each."""
    kinds = []
    for block in range(config.num_snapshots):
        kinds += ["snapshot"] * config.snapshot_games
        if block < config.num_snapshots - 1:
            kinds += ["learn"] * config.snapshot_every
    return kinds


@dataclasses.dataclass(frozen=True)
class Cell:
    teammate: str
    condition: str  # of CONDITIONS, or NO_LIBRARY for the from-scratch DQN
    method: str
    seed: int

    @property
    def path(self):
        return Path("runs") / self.teammate / self.condition / self.method / f"seed-{self.seed}"


def cells(config):
    """Every cell of the study, in the order they are played."""
    return [
        Cell(teammate, condition, method, seed)
        for seed in range(config.seeds)
        for teammate in config.teammates
        for method in config.methods
        for condition in (config.conditions if method != "scratch" else (NO_LIBRARY,))
    ]


def library_path(out, teammate, condition):
    return Path(out) / "libraries" / f"{teammate}-{condition}"


def check_library(library, config, where):
    """RunError unless `library` holds each teammate's counterpart and another entry (what
    the left-out condition identifies among)."""
    for teammate in config.teammates:
        counterpart = fidelity.COUNTERPARTS[teammate]
        if counterpart not in library.names or len(library) < 2:
            raise RunError(
                f"--library {where} holds {list(library.names)}: the study needs "
                f"{counterpart!r} (the counterpart of {teammate}) and at least one other entry"
            )


def write_libraries(out, library_dir, config):
    """The library each condition plays with, saved under OUT/libraries: the whole library
    (kept) and the library without the teammate's counterpart (left out)."""
    library, dqn_config = validate.load_library(library_dir)
    for teammate in config.teammates:
        counterpart = fidelity.COUNTERPARTS[teammate]
        others = [name for name in library.names if name != counterpart]
        for condition, names in (("kept", library.names), ("left_out", others)):
            path = library_path(out, teammate, condition)
            if not path.exists():  # written whole or not at all: a temporary name, renamed
                partial = path.with_name(path.name + ".partial")
                shutil.rmtree(partial, ignore_errors=True)
                library_lib.save(partial, library_lib.select(library, list(names)), dqn_config)
                partial.rename(path)


def cell_dir(study, cell):
    """The cell's run directory (a `hfo_bridge.validate` run)."""
    return Path(study["out"]) / cell.path


def cell_spec(study, cell):
    """The validation-run spec (`hfo_bridge.validate`) of one cell."""
    config = study_config(study)
    condition = CONDITIONS[0] if cell.condition == NO_LIBRARY else cell.condition
    return {
        "hfo_root": study["hfo_root"],
        "teammate": cell.teammate,
        "library": str(library_path(study["out"], cell.teammate, condition)),
        "method": cell.method,
        "policy": None,
        "episodes": len(schedule(config)),
        "seed": config.seed + 1000 * cell.seed,
        "identify_games": config.identify_games,
        "dqn": config.dqn,
        "out": str(cell_dir(study, cell)),
    }


def launch(spec, port, seed, in_process):
    """`validate.launch` with the server noted in the cell's logs: a worker killed without
    cleaning up leaves its server for `play` to end (`launcher.reap_all`)."""
    return validate.launch(spec, port, seed, in_process, note=True)


def run_cell(study, cell, connect=launch):
    """Play what is missing of one cell (resuming its learner); returns the cell."""
    config = study_config(study)
    spec = cell_spec(study, cell)
    if validate.open_run(spec, resume=Path(spec["out"], validate.RUN).exists()):
        validate.run_learner(
            spec,
            connect=connect,
            checkpoint_every=config.checkpoint_every,
            schedule=schedule(config),
        )
    return cell


def open_study(out, study, resume, force):
    """Write `study` as the study in `out`, or check it against the one there. RunError,
    touching nothing: a directory that is not a study (even with `force`), a study there
    without `resume` or `force`, `resume` with other settings (only `seeds` may grow), both
    flags, or a library inside `out` (`force` would delete it)."""
    out = Path(out)
    path = out / STUDY
    if resume and force:
        raise RunError("--resume continues the study in --out and --force discards it: pick one")
    if Path(study["library"]).resolve().is_relative_to(out.resolve()):
        raise RunError(f"--library {study['library']} lies inside --out {out}; move it out")
    if out.exists() and (not out.is_dir() or any(out.iterdir())) and not path.exists():
        raise RunError(f"{out} is not a reproduce-hfo study directory; choose another --out")
    if path.exists() and not force:
        if not resume:
            raise RunError(f"{out} already holds a study; pass --resume to continue it or --force")
        saved = json.loads(path.read_text())
        changed = {
            key: (saved.get(key), value)
            for key, value in study.items()
            if key not in ("config", "command") and saved.get(key) != value
        }
        # A key added since the study was saved: what it played then, the field's default.
        defaults = dataclasses.asdict(StudyConfig(preset=saved["config"]["preset"]))
        before = json.loads(json.dumps({**defaults, **saved["config"]}))
        changed.update(
            {
                f"config.{key}": (before.get(key), value)
                for key, value in study["config"].items()
                if before.get(key) != value and not (key == "seeds" and value > before["seeds"])
            }
        )
        if changed:
            raise RunError(f"--resume with other settings than {path}: {changed}; or --force")
    elif resume:
        raise RunError(f"--resume: no study to continue in {out}")
    if force and path.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(study, indent=2) + "\n")


def prepare(args):
    """Everything checked before any server starts: the study spec."""
    overrides = config_lib.parse_overrides(args.set or [])
    if args.seeds is not None:
        overrides["seeds"] = args.seeds
    if args.teammates:
        overrides["teammates"] = [t.strip() for t in args.teammates.split(",")]
    config = resolve(args.preset, overrides)
    if args.workers < 1:
        raise RunError(f"--workers must be >= 1, got {args.workers}")
    if args.ray_address:
        validate.import_ray(RAY_NEEDS)
    library, _ = validate.load_library(args.library)
    check_library(library, config, args.library)
    root = launcher.check_root(args.hfo_root)
    for teammate in config.teammates:
        launcher.check_teammate(teammate, root)
    launcher.load_hfo_module(root)
    return study_spec(config, root, args.library, library.names, args.out)


def study_spec(config, hfo_root, library, library_entries, out):
    """The study as `study.json` holds it (its JSON form, so that a resumed study compares
    like with like: tuples are lists there)."""
    study = {
        "hfo_root": str(hfo_root),
        "library": str(Path(library).resolve()),
        "library_entries": list(library_entries),
        "config": dataclasses.asdict(config),
        "out": str(Path(out).resolve()),
    }
    return json.loads(json.dumps(study))


def recorded(study, cell):
    """Trials recorded so far in `cell`."""
    return len(validate.read_results(cell_dir(study, cell)))


def _cell_worker(started, study, cell, connect):
    """A worker process: one cell, its output in the cell's logs. A RunError (a damaged
    checkpoint, a run directory that does not match) exits with BAD_RUN: replaying would not
    help."""
    started.set()
    launcher.exit_on_sigterm()  # the study ends workers with SIGTERM: stop their servers
    logs = cell_dir(study, cell) / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    redirect_output(logs / "worker.log")
    try:
        run_cell(study, cell, connect)
    except RunError as error:
        print(f"otlpp reproduce-hfo: {error}", file=sys.stderr, flush=True)
        sys.exit(BAD_RUN)


def ended(study, cell, proc, started, before, failures):
    """After `cell`'s worker exited: its noted server reaped; True if the cell is complete,
    False to start it again (a death); raises for a child that failed while starting, a
    RunError in it, or MAX_WORKER_FAILURES deaths in a row without a trial recorded."""
    logs = cell_dir(study, cell) / "logs"
    launcher.reap_all(logs)
    if proc.exitcode == 0:
        return True
    if not started.is_set():
        raise start_failure(proc.exitcode)
    tail = (logs / "worker.log").read_text()[-2000:]
    if proc.exitcode == BAD_RUN:
        raise RunError(f"{cell.path}: {tail.strip().splitlines()[-1]}")
    failures[cell] = 1 if recorded(study, cell) > before else failures.get(cell, 0) + 1
    if failures[cell] >= MAX_WORKER_FAILURES:
        raise launcher.HFOError(
            f"the worker of {cell.path} died {failures[cell]} times in a row without "
            f"recording a trial (exit code {proc.exitcode}); its log ends:\n{tail}"
        )
    return False


def play(study, workers=1, ray_address=None, connect=launch, progress=True):
    """Play every cell's missing trials, `workers` cells at once, each in a worker process
    of its own (a server each), or on a Ray cluster. A worker that dies is started again
    on its cell, which resumes from its checkpoint; the study stops when a cell fails
    MAX_WORKER_FAILURES times in a row without recording a trial, or with a RunError."""
    config = study_config(study)
    write_libraries(study["out"], study["library"], config)
    trials = len(schedule(config))
    todo = [cell for cell in cells(config) if recorded(study, cell) < trials]
    if ray_address:
        return play_ray(study, todo, ray_address)
    context = multiprocessing.get_context("spawn")
    running, failures = {}, {}

    def start(cell):
        started = context.Event()
        proc = context.Process(target=_cell_worker, args=(started, study, cell, connect))
        proc.start()
        running[cell] = (proc, started, recorded(study, cell))

    total = len(cells(config))
    with tqdm(total=total, initial=total - len(todo), desc="cells", disable=not progress) as bar:
        try:
            while todo or running:
                while todo and len(running) < workers:
                    start(todo.pop(0))
                for cell, (proc, started, before) in list(running.items()):
                    proc.join(timeout=0.5)
                    if proc.exitcode is None:
                        continue
                    del running[cell]
                    if ended(study, cell, proc, started, before, failures):
                        bar.update()
                    else:
                        todo.insert(0, cell)
        finally:
            for cell, (proc, *_) in running.items():
                if proc.is_alive():
                    proc.terminate()
                    proc.join(timeout=10)
                launcher.reap_all(cell_dir(study, cell) / "logs")


def play_ray(study, todo, address):
    """Each cell a Ray task owning one server for its life."""
    ray = validate.import_ray(RAY_NEEDS)
    ray.init(address=address)
    remote = ray.remote(num_cpus=2)(run_cell)
    ray.get([remote.remote(study, cell) for cell in todo])


# --- metrics and report, from the run directories alone ---------------------------------


def cell_rows(study, cell):
    """The cell's metrics rows, one per snapshot k: the goal fraction of its greedy games,
    the online goal fraction of the `window` learning episodes before it and of all of
    them, and the entry PLASTIC/OTLPP had identified by then (its beliefs after the last
    learning episode: snapshot games change nothing; None before any). Trials are in `schedule`
    order: snapshot k's games start at k * (snapshot_games + snapshot_every)."""
    config = study_config(study)
    records = validate.read_results(cell_dir(study, cell))
    kinds = schedule(config)
    if len(records) < len(kinds):
        raise RunError(f"{cell.path} is not complete ({len(records)} of {len(kinds)} trials)")
    played = [records[i] for i in range(len(kinds))]
    if [r["kind"] for r in played] != kinds:
        raise RunError(f"{cell.path}: its trials do not follow the study's schedule")
    games, block = config.snapshot_games, config.snapshot_games + config.snapshot_every
    learned = [r for r in played if r["kind"] == "learn"]
    rows = []
    for k in range(config.num_snapshots):
        snapshot = played[k * block : k * block + games]
        before = learned[: k * config.snapshot_every]
        window = before[-config.window :]
        goals = _goals(snapshot)
        rows.append(
            {
                "teammate": cell.teammate,
                "condition": cell.condition,
                "method": cell.method,
                "seed": cell.seed,
                "snapshot": k,
                "episode": k * config.snapshot_every,
                "goal_fraction": goals / games,
                "goals": goals,
                "games": games,
                "online_goal_fraction": _goals(window) / len(window) if window else None,
                "online_goal_fraction_all": _goals(before) / len(before) if before else None,
                "identified": before[-1].get("policy") if before else None,
                "steps_per_second": _rate(snapshot),
                "learn_steps_per_second": _rate(window),
            }
        )
    return rows


def _goals(records):
    return sum(r["status"] == "GOAL" for r in records)


def _rate(records):
    seconds = sum(r["seconds"] for r in records)
    return round(sum(r["steps"] for r in records) / seconds, 1) if seconds else None


def metrics(study):
    config = study_config(study)
    return [row for cell in cells(config) for row in cell_rows(study, cell)]


def interval(values):
    """(mean, sd, 95% t-interval half-width) over seeds; sd and half-width nan for one seed."""
    values = np.asarray(values, float)
    if len(values) < 2:
        return values.mean(), float("nan"), float("nan")
    sd = values.std(ddof=1)
    return values.mean(), sd, scipy.stats.t.ppf(0.975, len(values) - 1) * sd / np.sqrt(len(values))


def _cell_text(values):
    mean, sd, half = interval(values)
    if np.isnan(sd):
        return f"{mean:.2f}"
    return f"{mean:.2f} ± {sd:.2f} [{mean - half:.2f}, {mean + half:.2f}]"


def _number_text(value, digits=2):
    return "—" if value is None else f"{value:.{digits}f}"


def method_rows(rows, teammate, method, condition):
    """The rows of `method` with `teammate` in library `condition` (from scratch: its one)."""
    wanted = NO_LIBRARY if method == "scratch" else condition
    return [
        r
        for r in rows
        if (r["teammate"], r["method"], r["condition"]) == (teammate, method, wanted)
    ]


def report(study, rows, reference=None):
    """`report.md`: the paper's table shape for each library condition, the learning curves'
    figure, the identification picks and steps per second."""
    config = study_config(study)
    reference = reference or fidelity.load_reference()
    scripted = {t: reference["cells"].get(t, {}).get("scripted", {}).get("goal") for t in TEAMMATES}
    last = max(r["snapshot"] for r in rows)
    lines = [
        f"# The paper's study in real HFO ({config.preset})",
        "",
        f"`{study['command']}`; library `{study['library']}` "
        f"(entries {', '.join(study['library_entries'])}); seeds: {config.seeds}, "
        f"{config.episodes} learning episodes a run, a snapshot of "
        f"{config.snapshot_games} greedy games every {config.snapshot_every}; OTLPP "
        f"identifies over {config.identify_games} games; the learners' DQN is the "
        f"library's{' with ' + str(config.dqn) if config.dqn else ''}.",
        "",
        "Each cell: mean ± sd over seeds [95% t-interval] of the goal fraction over a run's "
        "learning episodes (the paper's table averages its runs' episodes), then of the last "
        f"snapshot and of the first after learning began (episode {config.snapshot_every}: "
        "the jump-start; at episode 0 PLASTIC-Policy and OTLPP have seen nothing and play the "
        "library's first entry). The paper's numbers and the four-line scripted rule (real "
        "HFO, `surrogate/data/hfo_reference.json`) beside them.",
    ]
    for condition in config.conditions:
        lines += [
            "",
            f"## {CONDITION_TITLES[condition]}",
            "",
            "| teammate | method | online (all episodes) | last snapshot | first after learning | "
            "paper | scripted rule |",
            "|---|---|---|---|---|---|---|",
        ]
        for teammate in config.teammates:
            for method in config.methods:
                picked = method_rows(rows, teammate, method, condition)
                final = [r for r in picked if r["snapshot"] == last]
                first = [r for r in picked if r["snapshot"] == min(1, last)]
                lines.append(
                    f"| {teammate} | {LABELS[method]} | "
                    f"{_cell_text([r['online_goal_fraction_all'] for r in final])} | "
                    f"{_cell_text([r['goal_fraction'] for r in final])} | "
                    f"{_cell_text([r['goal_fraction'] for r in first])} | "
                    f"{_number_text(PAPER.get(method, {}).get(teammate))} | "
                    f"{_number_text(scripted[teammate])} |"
                )
    lines += [
        "",
        f"![learning curves](figures/{FIGURE})",
        "",
        "## Identification (the entry PLASTIC-Policy and OTLPP settled on, over seeds)",
        "",
        "| teammate | condition | method | picks |",
        "|---|---|---|---|",
    ]
    for teammate in config.teammates:
        for condition in config.conditions:
            for method in [m for m in ("plastic", "otlpp") if m in config.methods]:
                picks = [
                    r["identified"]
                    for r in method_rows(rows, teammate, method, condition)
                    if r["snapshot"] == last
                ]
                text = ", ".join(f"{name} {picks.count(name)}" for name in sorted(set(picks)))
                lines.append(f"| {teammate} | {condition} | {LABELS[method]} | {text} |")
    lines += [
        "",
        "## Steps per second a server (learning episodes; snapshot games)",
        "",
        "| method | learning | snapshots |",
        "|---|---|---|",
    ]
    for method in config.methods:
        mine = [r for r in rows if r["method"] == method]
        rates = [
            [r[name] for r in mine if r[name]]
            for name in ("learn_steps_per_second", "steps_per_second")
        ]
        texts = [_number_text(np.mean(r) if r else None, 0) for r in rates]
        lines.append(f"| {LABELS[method]} | {texts[0]} | {texts[1]} |")
    return "\n".join(lines) + "\n"


def figure(study, rows, path):
    """Snapshot goal fraction over learning episodes, mean and a one-sd band over seeds
    (ddof 1, as the table), one panel per teammate and condition."""
    config = study_config(study)
    fig = Figure(figsize=(4.5 * len(config.conditions), 3.5 * len(config.teammates)))
    axes = fig.subplots(len(config.teammates), len(config.conditions), squeeze=False)
    for i, teammate in enumerate(config.teammates):
        for j, condition in enumerate(config.conditions):
            ax = axes[i][j]
            for method in config.methods:
                picked = method_rows(rows, teammate, method, condition)
                episodes = sorted({r["episode"] for r in picked})
                table = np.array(
                    [[r["goal_fraction"] for r in picked if r["episode"] == e] for e in episodes]
                )
                mean = table.mean(axis=1)
                sd = table.std(axis=1, ddof=1) if table.shape[1] > 1 else np.zeros_like(mean)
                ax.plot(episodes, mean, color=COLOURS[method], label=LABELS[method])
                ax.fill_between(episodes, mean - sd, mean + sd, color=COLOURS[method], alpha=0.2)
            ax.set_title(f"{teammate}, counterpart {condition.replace('_', ' ')}")
            ax.set_xlabel("learning episodes")
            ax.set_ylabel("goal fraction (snapshot)")
            ax.set_ylim(0, 1)
            ax.legend(fontsize="small")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)


def write_outputs(study):
    """metrics.json/.csv, report.md and the figure, from the run directories alone."""
    out = Path(study["out"])
    rows = metrics(study)
    (out / "metrics.json").write_text(json.dumps(rows, indent=1) + "\n")
    with open(out / "metrics.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    figure(study, rows, out / "figures" / FIGURE)
    text = report(study, rows)
    (out / "report.md").write_text(text)
    return text


def reproduce_hfo(args):
    """`otlpp reproduce-hfo`: check, play what is missing, write and print the report."""
    study = prepare(args)
    study["command"] = args.command_line
    open_study(study["out"], study, args.resume, args.force)
    start = time.perf_counter()
    play(study, workers=args.workers, ray_address=args.ray_address)
    text = write_outputs(study)
    print(text)
    print(f"({time.perf_counter() - start:.0f} s)")
    return text

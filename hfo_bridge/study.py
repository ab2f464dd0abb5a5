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

import concurrent.futures
import csv
import dataclasses
import json
import multiprocessing
import shutil
import time
from pathlib import Path

import numpy as np
import scipy.stats
from matplotlib.figure import Figure
from tqdm import tqdm

from hfo_bridge import launcher, validate
from hfo_bridge.validate import RunError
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
MAX_WORKER_FAILURES = 3  # worker deaths in a row, no cell finished, that stop the study
# The paper's Table 2 (goal fraction averaged over its runs) and the calibration's four-line
# `scripted` rule (1,000 real episodes a teammate, surrogate/data/hfo_reference.json).
PAPER = {"otlpp": {"base": 0.40, "helios": 0.62}, "plastic": {"base": 0.37, "helios": 0.61}}
LABELS = {"plastic": "PLASTIC-Policy", "otlpp": "OTLPP", "scratch": "from scratch"}
COLOURS = {"plastic": "tab:blue", "otlpp": "tab:red", "scratch": "tab:green"}
FIGURE = "learning_curves.png"


@dataclasses.dataclass(frozen=True)
class StudyConfig:
    """One study: its sizes (a preset's, `--set` overrides) and what it plays."""

    preset: str
    teammates: tuple[str, ...] = TEAMMATES
    seeds: int = 3
    episodes: int = 500  # learning episodes a cell (OTLPP's identification games included)
    snapshot_every: int = 100  # learning episodes between snapshots
    snapshot_games: int = 50  # greedy games a snapshot (the paper's 200)
    identify_games: int = 25  # OTLPP's PLASTIC phase (the paper's)
    window: int = 100  # learning episodes of the online goal fraction's moving window
    checkpoint_every: int = validate.CHECKPOINT_EVERY  # trials between learner checkpoints
    seed: int = 0

    def __post_init__(self):
        unknown = [t for t in self.teammates if t not in TEAMMATES]
        if unknown or not self.teammates or len(set(self.teammates)) != len(self.teammates):
            raise RunError(
                f"teammates={list(self.teammates)}: need distinct teammates HFO has offline; "
                f"unknown: {unknown}; valid: {list(TEAMMATES)}"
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
    # About an hour on 2 cores (2 servers), 3 seeds.
    "hfo-quick": {},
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
    values = {**PRESETS[preset], **(overrides or {})}
    fields = {f.name for f in dataclasses.fields(StudyConfig)} - {"preset"}
    unknown = sorted(set(values) - fields)
    if unknown:
        raise RunError(f"unknown study keys {unknown}; valid keys: {sorted(fields)}")
    try:
        values = {k: config_lib.coerce(StudyConfig, k, v) for k, v in values.items()}
    except ValueError as error:
        raise RunError(str(error)) from None
    return StudyConfig(preset=preset, **values)


def study_config(study):
    """The StudyConfig a study spec (`study.json`) holds."""
    return StudyConfig(**{**study["config"], "teammates": tuple(study["config"]["teammates"])})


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
        for method in METHODS
        for condition in (CONDITIONS if method != "scratch" else (NO_LIBRARY,))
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
            if not path.exists():
                library_lib.save(path, library_lib.select(library, list(names)), dqn_config)


def cell_spec(study, cell):
    """The validation-run spec (`hfo_bridge.validate`) of one cell."""
    config = study["config"]
    condition = CONDITIONS[0] if cell.condition == NO_LIBRARY else cell.condition
    return {
        "hfo_root": study["hfo_root"],
        "teammate": cell.teammate,
        "library": str(library_path(study["out"], cell.teammate, condition)),
        "method": cell.method,
        "policy": None,
        "episodes": len(schedule(study_config(study))),
        "seed": config["seed"] + 1000 * cell.seed,
        "identify_games": config["identify_games"],
        "out": str(Path(study["out"]) / cell.path),
    }


def run_cell(study, cell, connect=validate.launch):
    """Play what is missing of one cell (resuming its learner); returns the cell."""
    config = study_config(study)
    spec = cell_spec(study, cell)
    validate.open_run(spec, resume=Path(spec["out"], validate.RUN).exists())
    if len(validate.read_results(spec["out"])) < spec["episodes"]:
        validate.run_learner(
            spec,
            connect=connect,
            checkpoint_every=config.checkpoint_every,
            schedule=schedule(config),
        )
    return cell


def open_study(out, study, resume, force):
    """Write `study` as the study in `out`, or check it against the one there: RunError,
    touching nothing, for another study (unless `force`, which only a study dir allows) or
    a directory that is not a study. Only `seeds` may grow on `--resume`."""
    out = Path(out)
    path = out / STUDY
    if out.exists() and any(out.iterdir()) and not path.exists():
        raise RunError(f"{out} is not a reproduce-hfo study directory; choose another --out")
    if path.exists() and not force:
        saved = json.loads(path.read_text())
        if not resume:
            raise RunError(f"{out} already holds a study; pass --resume to continue it or --force")
        changed = {
            key: (saved.get(key), value)
            for key, value in study.items()
            if key not in ("config", "command") and saved.get(key) != value
        }
        changed.update(
            {
                f"config.{key}": (saved["config"].get(key), value)
                for key, value in study["config"].items()
                if key != "seeds" and saved["config"].get(key) != value
            }
        )
        if changed:
            raise RunError(f"--resume with other settings than {path}: {changed}; or --force")
    elif resume and not path.exists():
        raise RunError(f"--resume: no study to continue in {out}")
    if force and path.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(study, indent=2) + "\n")


def prepare(args):
    """Everything checked before any server starts: the study spec."""
    overrides = config_lib.parse_overrides(args.set or [])
    for name in ("seeds",):
        if getattr(args, name) is not None:
            overrides[name] = getattr(args, name)
    if args.teammates:
        overrides["teammates"] = [t.strip() for t in args.teammates.split(",")]
    config = resolve(args.preset, overrides)
    if args.workers < 1:
        raise RunError(f"--workers must be >= 1, got {args.workers}")
    library, _ = validate.load_library(args.library)
    check_library(library, config, args.library)
    root = launcher.check_root(args.hfo_root)
    for teammate in config.teammates:
        launcher.check_teammate(teammate, root)
    launcher.load_hfo_module(root)
    study = {
        "hfo_root": str(root),
        "library": str(Path(args.library).resolve()),
        "library_entries": list(library.names),
        "config": dataclasses.asdict(config),
        "out": str(Path(args.out).resolve()),
    }
    return study


def play(study, workers=1, ray_address=None, connect=validate.launch, progress=True):
    """Play every cell's missing trials, `workers` cells at once in worker processes (when a
    worker dies the others are stopped too, and every unfinished cell resumes from its
    checkpoint in fresh workers), or on a Ray cluster."""
    config = study_config(study)
    write_libraries(study["out"], study["library"], config)
    todo = cells(config)
    if ray_address:
        return play_ray(study, todo, ray_address)
    context = multiprocessing.get_context("spawn")
    broken = 0  # worker deaths in a row with no cell finished between them
    with tqdm(total=len(todo), desc="cells", disable=not progress) as bar:
        while todo:
            with concurrent.futures.ProcessPoolExecutor(workers, mp_context=context) as pool:
                futures = {pool.submit(run_cell, study, cell, connect): cell for cell in todo}
                for future in concurrent.futures.as_completed(futures):
                    try:
                        future.result()
                    except concurrent.futures.process.BrokenProcessPool:
                        continue
                    todo.remove(futures[future])
                    broken = 0
                    bar.update()
            if todo:
                broken += 1
                if broken >= MAX_WORKER_FAILURES:
                    raise launcher.HFOError(
                        f"study workers died {broken} times without finishing a cell; the "
                        f"cells' logs are under {Path(study['out']) / 'runs'}"
                    )


def play_ray(study, todo, address):
    """Each cell a Ray task owning one server for its life."""
    try:
        import ray
    except ImportError as error:
        raise ImportError(
            "--ray-address needs Ray: pip install 'otlpp-jax[cluster]'; HFO must be installed "
            "at the same --hfo-root on every node, and OUT on a filesystem every node shares"
        ) from error
    ray.init(address=address)
    remote = ray.remote(num_cpus=2)(run_cell)
    ray.get([remote.remote(study, cell) for cell in todo])


# --- metrics and report, from the run directories alone ---------------------------------


def cell_rows(study, cell):
    """The cell's metrics rows, one per snapshot: its greedy goal fraction, the online goal
    fraction of the `window` learning episodes before it, and the entry PLASTIC/OTLPP
    had identified by then."""
    config = study_config(study)
    records = validate.read_results(Path(study["out"]) / cell.path)
    kinds = schedule(config)
    if len(records) < len(kinds):
        raise RunError(f"{cell.path} is not complete ({len(records)} of {len(kinds)} trials)")
    learned, snapshots = [], {}
    snapshot = 0
    for index, kind in enumerate(kinds):
        record = records[index]
        if kind == "learn":
            learned.append(record)
            snapshot = len(learned) // config.snapshot_every
        else:
            snapshots.setdefault(snapshot, []).append((record, list(learned)))
    rows = []
    for index, games in sorted(snapshots.items()):
        before = games[0][1]
        window = before[-config.window :]
        goals = sum(r["status"] == "GOAL" for r, _ in games)
        last = games[-1][0]
        rows.append(
            {
                "teammate": cell.teammate,
                "condition": cell.condition,
                "method": cell.method,
                "seed": cell.seed,
                "snapshot": index,
                "episode": index * config.snapshot_every,
                "goal_fraction": goals / len(games),
                "goals": goals,
                "games": len(games),
                "online_goal_fraction": (
                    sum(r["status"] == "GOAL" for r in window) / len(window) if window else None
                ),
                "learn_goal_fraction": (
                    sum(r["status"] == "GOAL" for r in before) / len(before) if before else None
                ),
                "identified": last.get("policy"),
                "steps_per_second": _rate(r for r, _ in games),
                "learn_steps_per_second": _rate(window),
            }
        )
    return rows


def _rate(records):
    records = list(records)
    seconds = sum(r["seconds"] for r in records)
    return round(sum(r["steps"] for r in records) / seconds, 1) if seconds else None


def metrics(study):
    config = study_config(study)
    return [row for cell in cells(config) for row in cell_rows(study, cell)]


def interval(values):
    """(mean, sd, 95% t-interval half-width) over seeds; the half-width nan for one seed."""
    values = np.asarray(values, float)
    if len(values) < 2:
        return values.mean(), 0.0, float("nan")
    sd = values.std(ddof=1)
    return values.mean(), sd, scipy.stats.t.ppf(0.975, len(values) - 1) * sd / np.sqrt(len(values))


def _cell_text(values):
    mean, sd, half = interval(values)
    ci = "" if np.isnan(half) else f" [{mean - half:.2f}, {mean + half:.2f}]"
    return f"{mean:.2f} ± {sd:.2f}{ci}"


def _paper_text(method, teammate):
    value = PAPER.get(method, {}).get(teammate)
    return "—" if value is None else f"{value:.2f}"


def report(study, rows, reference=None):
    """`report.md`: the paper's table shape for each library condition, the learning curves'
    figure, the identification picks and steps per second."""
    config = study["config"]
    reference = reference or fidelity.load_reference()
    scripted = {
        t: reference["cells"][t]["scripted"]["goal"]
        for t in config["teammates"]
        if "scripted" in reference["cells"].get(t, {})
    }
    last = max(r["snapshot"] for r in rows)
    lines = [
        f"# The paper's study in real HFO ({config['preset']})",
        "",
        f"`{study.get('command', 'otlpp reproduce-hfo')}`; library `{study['library']}` "
        f"(entries {', '.join(study['library_entries'])}); {config['seeds']} seeds, "
        f"{config['episodes']} learning episodes a run, a snapshot of "
        f"{config['snapshot_games']} greedy games every {config['snapshot_every']}; OTLPP "
        f"identifies over {config['identify_games']} games.",
        "",
        "Each cell: mean ± sd over seeds [95% t-interval] of the goal fraction over a run's "
        "learning episodes (the paper's table averages its runs' episodes), then of the last "
        "snapshot. The paper's numbers and the four-line scripted rule (real HFO) beside them.",
    ]
    for condition in CONDITIONS:
        lines += [
            "",
            f"## {CONDITION_TITLES[condition]}",
            "",
            "| teammate | method | online (all episodes) | last snapshot | first snapshot | "
            "paper | scripted rule |",
            "|---|---|---|---|---|---|---|",
        ]
        for teammate in config["teammates"]:
            for method in METHODS:
                wanted = NO_LIBRARY if method == "scratch" else condition
                picked = [
                    r
                    for r in rows
                    if r["teammate"] == teammate
                    and r["method"] == method
                    and r["condition"] == wanted
                ]
                final = [r for r in picked if r["snapshot"] == last]
                first = [r for r in picked if r["snapshot"] == 0]
                lines.append(
                    f"| {teammate} | {LABELS[method]} | "
                    f"{_cell_text([r['learn_goal_fraction'] for r in final])} | "
                    f"{_cell_text([r['goal_fraction'] for r in final])} | "
                    f"{_cell_text([r['goal_fraction'] for r in first])} | "
                    f"{_paper_text(method, teammate)} | "
                    f"{scripted.get(teammate, float('nan')):.2f} |"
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
    for teammate in config["teammates"]:
        for condition in CONDITIONS:
            for method in ("plastic", "otlpp"):
                key = (teammate, condition, method)
                picks = [
                    r["identified"]
                    for r in rows
                    if r["snapshot"] == last and (r["teammate"], r["condition"], r["method"]) == key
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
    for method in METHODS:
        mine = [r for r in rows if r["method"] == method]
        learn = [r["learn_steps_per_second"] for r in mine if r["learn_steps_per_second"]]
        greedy = [r["steps_per_second"] for r in mine if r["steps_per_second"]]
        lines.append(
            f"| {LABELS[method]} | {np.mean(learn) if learn else float('nan'):.0f} | "
            f"{np.mean(greedy) if greedy else float('nan'):.0f} |"
        )
    return "\n".join(lines) + "\n"


def figure(study, rows, path):
    """Snapshot goal fraction over learning episodes, mean and a one-sd band over seeds, one
    panel per teammate and condition."""
    config = study["config"]
    fig = Figure(figsize=(4.5 * len(CONDITIONS), 3.5 * len(config["teammates"])))
    axes = fig.subplots(len(config["teammates"]), len(CONDITIONS), squeeze=False)
    for i, teammate in enumerate(config["teammates"]):
        for j, condition in enumerate(CONDITIONS):
            ax = axes[i][j]
            for method in METHODS:
                wanted = NO_LIBRARY if method == "scratch" else condition
                picked = [
                    r
                    for r in rows
                    if (r["teammate"], r["method"], r["condition"]) == (teammate, method, wanted)
                ]
                episodes = sorted({r["episode"] for r in picked})
                table = np.array(
                    [[r["goal_fraction"] for r in picked if r["episode"] == e] for e in episodes]
                )
                mean, sd = table.mean(axis=1), table.std(axis=1)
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
    study["command"] = getattr(args, "command_line", "otlpp reproduce-hfo")
    open_study(study["out"], study, args.resume, args.force)
    start = time.perf_counter()
    play(study, workers=args.workers, ray_address=args.ray_address)
    text = write_outputs(study)
    print(text)
    print(f"({time.perf_counter() - start:.0f} s)")
    return text

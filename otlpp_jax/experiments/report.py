"""`report.md` and figures of a run directory, built from its files alone (re-runnable).

The main table has the paper's shape (teammate x {PLASTIC-Policy, OTLPP}, plus from-scratch),
each cell the mean and standard deviation over seeds of a run's average snapshot goal
fraction, with the paper's published numbers beside ours. Figures: learning curves with a
one-standard-deviation band per method (one panel per teammate, like the paper's results
figure), the cross-play matrix as a heatmap, belief trajectories during identification.
"""

import json
import re
import shutil
from pathlib import Path

import numpy as np
import scipy.stats
from matplotlib.figure import Figure

from otlpp_jax.experiments import run_dir as run_dir_lib
from otlpp_jax.experiments.config import PAPER_RESULTS

LABELS = {"plastic": "PLASTIC-Policy", "otlpp": "OTLPP", "scratch": "from scratch"}
COLOURS = {"plastic": "tab:blue", "otlpp": "tab:red", "scratch": "tab:green"}
FIGURES = ("learning_curves.png", "cross_play.png", "beliefs.png")
JUMP_START_SNAPSHOTS = (0, 1)  # right after transfer, and after the first stretch of learning


def load(run):
    """(metrics, cross-play, identification rows, belief trajectories) of a run directory."""
    tables = [json.loads((run / f"{name}.json").read_text()) for name in ("metrics", "cross_play")]
    identified = json.loads((run / "identification.json").read_text())
    with np.load(run / "beliefs.npz") as data:
        trajectories = {name: data[name] for name in data.files if name != "names"}
    return *tables, identified, trajectories


def curves(metrics, method, teammate):
    """(steps, goal fractions of shape (seeds, snapshots)) of one method with one teammate."""
    rows = [r for r in metrics if r["method"] == method and r["teammate"] == teammate]
    steps = sorted({r["step"] for r in rows})
    seeds = sorted({r["seed"] for r in rows})
    table = np.full((len(seeds), len(steps)), np.nan)
    for r in rows:
        table[seeds.index(r["seed"]), steps.index(r["step"])] = r["goal_fraction"]
    return np.asarray(steps), table


def mean_std(values):
    values = np.asarray(values, dtype=float)
    return f"{values.mean():.2f} ± {values.std():.2f}"


def welch_p(a, b):
    """Two-sided p-value of Welch's t-test that `a` and `b` (values over seeds) share a mean;
    nan for a single seed or when neither varies. Written out rather than scipy's ttest_ind,
    which warns of precision loss (and may return noise) when one sample is constant: its
    variance is exactly 0 here."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if min(len(a), len(b)) < 2:
        return float("nan")
    shares = [0.0 if np.ptp(x) == 0 else np.var(x, ddof=1) / len(x) for x in (a, b)]
    spread = sum(shares)
    if spread == 0.0:
        return float("nan")
    t = (a.mean() - b.mean()) / np.sqrt(spread)
    df = spread**2 / sum(share**2 / (len(x) - 1) for share, x in zip(shares, (a, b), strict=True))
    return float(2.0 * scipy.stats.t.sf(abs(t), df))


def p_text(p):
    return "—" if np.isnan(p) else f"{p:.3f}"


def jump_start(metrics, teammate, snapshot):
    """(OTLPP's, from-scratch's goal fractions over seeds, Welch p) at snapshot index `snapshot`."""
    otlpp = curves(metrics, "otlpp", teammate)[1][:, snapshot]
    scratch = curves(metrics, "scratch", teammate)[1][:, snapshot]
    return otlpp, scratch, welch_p(otlpp, scratch)


def diagonal_wins(crossed, teammates):
    """(columns whose best learned policy is the one trained with that teammate, how many of
    those lead the runner-up by more than two standard errors of the difference: the binomial
    noise of each cell's games)."""
    games = {(r["policy"], r["teammate"]): r["games"] for r in crossed}
    matrix = cross_matrix(crossed, teammates)
    wins = clear = 0
    for j, teammate in enumerate(teammates):
        column = matrix[:, j]
        if np.argmax(column) != j:
            continue
        second = int(np.argmax(np.where(np.arange(len(column)) == j, -np.inf, column)))
        p1, p2 = column[j], column[second]
        n1, n2 = games[teammate, teammate], games[teammates[second], teammate]
        wins += 1
        clear += int(p1 - p2 > 2 * np.sqrt(p1 * (1 - p1) / n1 + p2 * (1 - p2) / n2))
    return wins, clear


def checks(config, metrics, crossed, identified):
    """The issue's three headline checks, as (text, passed) pairs."""
    teammates = list(config.teammates)
    in_library = [r for r in identified if r["case"] == "in_library"]
    correct = sum(r["correct"] for r in in_library)
    accuracy = correct / len(in_library)
    diagonal, clear = diagonal_wins(crossed, teammates)
    lines = [
        (
            f"Identification (teammate in the library): {correct}/{len(in_library)} runs "
            f"({accuracy:.0%}) pick the right entry when OTLPP would stop identifying "
            f"({config.identify_games} games). Target: at least 90%.",
            accuracy >= 0.9,
        ),
        (
            f"Cross-play: the best policy for a teammate is the one trained with it for "
            f"{diagonal}/{len(teammates)} teammates ({clear} by more "
            "than two binomial standard errors). Target: at least 4 of 5.",
            diagonal >= len(teammates) - 1,
        ),
    ]
    for snapshot in JUMP_START_SNAPSHOTS:
        compared = [jump_start(metrics, teammate, snapshot) for teammate in teammates]
        wins = sum(int(otlpp.mean() > scratch.mean()) for otlpp, scratch, _ in compared)
        significant = sum(int(p < 0.05) for *_, p in compared)
        step = snapshot * config.snapshot_every
        what = "right after transfer" if snapshot == 0 else "the first snapshot after learning"
        lines.append(
            (
                f"Jump-start at step {step} ({what}): OTLPP's mean snapshot beats the "
                f"from-scratch DQN's for {wins}/{len(teammates)} teammates ({significant} of "
                "the differences with Welch's p < 0.05 over seeds). Target: at least 4 of 5.",
                wins >= len(teammates) - 1,
            )
        )
    return lines


def cross_matrix(crossed, teammates):
    """matrix[i, j]: goal fraction of the policy trained with teammate i, playing with j (the
    reference policies' rows are left out)."""
    matrix = np.zeros((len(teammates), len(teammates)))
    for r in (r for r in crossed if r["policy"] in teammates):
        matrix[teammates.index(r["policy"]), teammates.index(r["teammate"])] = r["goal_fraction"]
    return matrix


def reference_rows(crossed, teammates):
    """{fixed policy: goal fraction with each teammate}: the cross-play rows not learned."""
    table = {}
    for r in crossed:
        if r["policy"] not in teammates:
            table.setdefault(r["policy"], {})[r["teammate"]] = r["goal_fraction"]
    return {policy: [row[t] for t in teammates] for policy, row in table.items()}


def write(config, run):
    """Write `report.md` and `figures/*.png` into the run directory `run` (a RunDir)."""
    metrics, crossed, identified, trajectories = load(run)
    teammates = list(config.teammates)
    everyone = list(dict.fromkeys(r["teammate"] for r in metrics))
    figures = run / "figures"
    figures.mkdir(exist_ok=True)
    plot_learning_curves(metrics, everyone, figures / FIGURES[0])
    plot_cross_play(cross_matrix(crossed, teammates), teammates, figures / FIGURES[1])
    plot_beliefs(trajectories, teammates, figures / FIGURES[2])

    lines = [
        f"# OTLPP on the surrogate: `{config.preset}` preset",
        "",
        f"{config.seeds} seeds per method and teammate; library entries trained for "
        f"{config.library_timesteps:,} steps; each method runs {config.learn_timesteps:,} steps "
        f"with a snapshot every {config.snapshot_every:,} scored over {config.eval_games} greedy "
        f"games; DQN hidden layers {list(config.dqn.hidden_sizes)}. Full config: `config.json`.",
        "",
        "## Checks",
        "",
    ]
    lines += [
        f"- [{'x' if ok else ' '}] {text}"
        for text, ok in checks(config, metrics, crossed, identified)
    ]
    lines += [
        "",
        "## Goal fraction by teammate (the paper's table)",
        "",
        "Mean ± standard deviation over seeds of each run's average snapshot goal fraction "
        "(its entry left out of the library). The paper's numbers are averages over 100,000 "
        "episodes in real HFO, for reference, not for equality.",
        "",
        "| teammate | PLASTIC-Policy | OTLPP | from scratch | paper PLASTIC-Policy | paper OTLPP |",
        "|---|---|---|---|---|---|",
    ]
    for teammate in everyone:
        cells = [mean_std(np.nanmean(curves(metrics, m, teammate)[1], axis=1)) for m in LABELS]
        paper = PAPER_RESULTS.get(teammate, {})
        published = [f"{paper[m]:.2f}" if m in paper else "—" for m in ("plastic", "otlpp")]
        lines.append(f"| {teammate} | " + " | ".join(cells + published) + " |")
    lines += [
        "",
        "## Final snapshot",
        "",
        "| teammate | " + " | ".join(LABELS.values()) + " |",
        "|---" * (len(LABELS) + 1) + "|",
    ]
    for teammate in everyone:
        cells = [mean_std(curves(metrics, m, teammate)[1][:, -1]) for m in LABELS]
        lines.append(f"| {teammate} | " + " | ".join(cells) + " |")
    lines += ["", "## Learning curves", "", f"![learning curves](figures/{FIGURES[0]})", ""]
    lines += jump_start_section(config, metrics, everyone)
    lines += cross_play_section(crossed, teammates)
    lines += identification_section(config, identified, teammates)
    run_dir_lib.write_text(run / "report.md", "\n".join(lines) + "\n")


def jump_start_section(config, metrics, teammates):
    lines = [
        "## Jump-start",
        "",
        "OTLPP and the from-scratch DQN at the first two snapshots: mean ± standard deviation "
        "over seeds, and the two-sided p-value of Welch's t-test (— where neither varies). At "
        "step 0 the from-scratch DQN is its untrained network, whose greedy play is a draw of "
        "its initial weights: single seeds range from nearly nothing to better than the "
        "teammate alone, so few seeds tell small differences from noise.",
        "",
        "| teammate | step | OTLPP | from scratch | p |",
        "|---|---|---|---|---|",
    ]
    for teammate in teammates:
        for snapshot in JUMP_START_SNAPSHOTS:
            otlpp, scratch, p = jump_start(metrics, teammate, snapshot)
            lines.append(
                f"| {teammate} | {snapshot * config.snapshot_every:,} | {mean_std(otlpp)} | "
                f"{mean_std(scratch)} | {p_text(p)} |"
            )
    return lines + [""]


def cross_play_section(crossed, teammates):
    matrix = cross_matrix(crossed, teammates)
    lines = [
        "## Cross-play",
        "",
        "Goal fraction of the library policy trained with the row's teammate, playing greedily "
        "with the column's; the best policy for each teammate is in bold.",
        "",
        "| policy \\ teammate | " + " | ".join(teammates) + " |",
        "|---" * (len(teammates) + 1) + "|",
    ]
    best = matrix.argmax(axis=0)
    for i, policy in enumerate(teammates):
        cells = [
            f"**{matrix[i, j]:.2f}**" if best[j] == i else f"{matrix[i, j]:.2f}"
            for j in range(len(teammates))
        ]
        lines.append(f"| {policy} | " + " | ".join(cells) + " |")
    references = reference_rows(crossed, teammates)
    for policy, values in references.items():
        lines.append(f"| *{policy}* | " + " | ".join(f"*{v:.2f}*" for v in values) + " |")
    if references:
        lines += [
            "",
            "In italics, not learned and not in the check: `surrogate.calibration`'s fixed "
            "policies (`noop` leaves the teammate to play alone, `scripted` is an agent2d-like "
            "rule). Where no learned policy beats `scripted` in a column, a rule that learns "
            "nothing partners that teammate as well.",
        ]
    return lines + ["", f"![cross-play](figures/{FIGURES[1]})", ""]


def identification_section(config, identified, teammates):
    lines = [
        "## Identification",
        "",
        f"PLASTIC-Policy with all {len(teammates)} entries, {config.identification_steps:,} "
        f"steps per seed: the entry picked when OTLPP would stop ({config.identify_games} "
        "games), and after how many steps the pick settles on the truth for good.",
        "",
        "| teammate | right picks | median steps to settle | mean final belief in truth |",
        "|---|---|---|---|",
    ]
    for teammate in teammates:
        rows = [r for r in identified if r["case"] == "in_library" and r["teammate"] == teammate]
        settled = [r["steps_to_settle"] for r in rows if r["steps_to_settle"] is not None]
        median = (
            f"{np.median(settled):.0f} ({len(settled)}/{len(rows)} settle)" if settled else "never"
        )
        final = np.mean([r["final_belief_in_truth"] for r in rows])
        right = sum(r["correct"] for r in rows)
        lines.append(f"| {teammate} | {right}/{len(rows)} | {median} | {final:.2f} |")
    lines += [
        "",
        "Entries OTLPP picked when the teammate was left out of the library (or unseen):",
        "",
        "| teammate | picks (count over seeds) | mean identification steps |",
        "|---|---|---|",
    ]
    for teammate in dict.fromkeys(r["teammate"] for r in identified if r["case"] != "in_library"):
        rows = [r for r in identified if r["case"] != "in_library" and r["teammate"] == teammate]
        picks = {}
        for r in rows:
            picks[r["picked"]] = picks.get(r["picked"], 0) + 1
        shown = ", ".join(f"{name} {count}" for name, count in sorted(picks.items()))
        steps = np.mean([r["identify_steps"] for r in rows])
        lines.append(f"| {teammate} | {shown} | {steps:.0f} |")
    return lines + ["", f"![beliefs](figures/{FIGURES[2]})", ""]


def panels(count, width=3.2, height=2.6):
    """A Figure with `count` panels in rows of at most 5, and the flat list of axes."""
    columns = min(count, 5)
    rows = -(-count // columns)
    figure = Figure(figsize=(width * columns, height * rows), layout="constrained")
    axes = np.atleast_1d(figure.subplots(rows, columns, squeeze=False)).ravel()
    for ax in axes[count:]:
        ax.set_visible(False)
    return figure, axes[:count]


def plot_learning_curves(metrics, teammates, path):
    """One panel per teammate: each method's mean goal fraction with a one-std band."""
    figure, axes = panels(len(teammates))
    for ax, teammate in zip(axes, teammates, strict=True):
        for method, label in LABELS.items():
            steps, table = curves(metrics, method, teammate)
            mean, std = np.nanmean(table, axis=0), np.nanstd(table, axis=0)
            ax.plot(steps, mean, color=COLOURS[method], label=label)
            ax.fill_between(steps, mean - std, mean + std, color=COLOURS[method], alpha=0.2)
        ax.set_title(teammate)
        ax.set_xlabel("env steps")
        ax.set_ylim(0.0, 1.0)
    axes[0].set_ylabel("goal fraction")
    axes[0].legend(fontsize="small")
    figure.savefig(path, dpi=110)


def plot_cross_play(matrix, teammates, path):
    figure = Figure(figsize=(5.2, 4.4), layout="constrained")
    ax = figure.subplots()
    image = ax.imshow(matrix, vmin=0.0, vmax=max(1e-6, matrix.max()), cmap="viridis")
    for i in range(len(teammates)):
        for j in range(len(teammates)):
            ax.text(j, i, f"{matrix[i, j]:.2f}", ha="center", va="center", color="w", fontsize=8)
    ax.set_xticks(range(len(teammates)), teammates, rotation=30)
    ax.set_yticks(range(len(teammates)), teammates)
    ax.set_xlabel("teammate")
    ax.set_ylabel("policy trained with")
    figure.colorbar(image, ax=ax, label="goal fraction")
    figure.savefig(path, dpi=110)


def plot_beliefs(trajectories, teammates, path):
    """One panel per teammate: mean belief in each library entry over the identification."""
    figure, axes = panels(len(teammates))
    for ax, teammate in zip(axes, teammates, strict=True):
        beliefs = trajectories[teammate]
        steps = np.arange(1, beliefs.shape[1] + 1)
        for k, name in enumerate(teammates):
            mean = beliefs[:, :, k].mean(axis=0)
            ax.plot(steps, mean, label=name, linewidth=2.5 if name == teammate else 1.0)
        ax.set_title(f"teammate: {teammate}")
        ax.set_xlabel("steps")
        ax.set_ylim(0.0, 1.0)
    axes[0].set_ylabel("mean belief")
    axes[0].legend(fontsize="small")
    figure.savefig(path, dpi=110)


def _figure_value(value):
    if value is None:  # a figure without a target
        return ""
    if isinstance(value, float):
        return f"{value:.3g}" if abs(value) < 1000 else f"{value:,.0f}"
    return ", ".join(map(str, value)) if isinstance(value, list) else str(value)


def bench_page(results, command):
    """The performance page of a `nox -s bench` JSON: the machine, then a table per benchmark
    of its figures (each a ratio to a baseline of the same run), the method under each."""
    machine = results["machine"]
    lines = [
        "# Performance",
        "",
        f"Generated by `{command}` from `nox -s bench`'s JSON; do not edit by hand.",
        "",
        f"Measured {machine['date']} on {machine['cpu_count']} cores ({machine['processor']}, "
        f"{machine['backend']}: {', '.join(machine['devices'])}), Python {machine['python']}, "
        f"JAX {machine['jax']}; load average {machine['load_average_at_start'][0]:.1f} at the "
        f"start, {machine['load_average_at_end'][0]:.1f} at the end. Every figure is measured "
        "beside its baseline, interleaved in the same run (these machines are noisy).",
    ]
    skip = {"name", "benchmark", "baseline", "method"}
    for name in dict.fromkeys(f["benchmark"] for f in results["figures"]):
        figures = [f for f in results["figures"] if f["benchmark"] == name]
        columns = list(dict.fromkeys(k for f in figures for k in f if k not in skip))
        lines += ["", f"## {name}", "", "| figure | " + " | ".join(columns) + " | baseline |"]
        lines.append("|---" * (len(columns) + 2) + "|")
        for f in figures:
            cells = [_figure_value(f[k]) if k in f else "" for k in columns]
            baseline = f.get("baseline", {}).get("name", "")
            lines.append(f"| {f['name']} | " + " | ".join(cells) + f" | {baseline} |")
        lines += [""] + [f"- {f['name']}: {f['method']}" for f in figures if "method" in f]
    return "\n".join(lines) + "\n"


def write_page(run, page, command):
    """A docs page from a finished run directory (`otlpp reproduce`'s or `otlpp
    reproduce-hfo`'s): its `report.md` under a line naming `command`, each figure the report
    shows copied beside the page as `<page stem>_<figure>`; or from a `nox -s bench` JSON, the
    performance page (`bench_page`). Checked before anything is written."""
    run, page = Path(run), Path(page)
    if page.suffix != ".md" or not page.parent.is_dir():
        raise ValueError(f"the page must be a .md file in an existing directory, got {page}")
    if run.is_file():
        try:
            results = json.loads(run.read_text())
            text = bench_page(results, command)
        except (ValueError, KeyError, TypeError) as error:
            raise ValueError(f"{run} is not a `nox -s bench` JSON ({error!r})") from None
        run_dir_lib.write_text(page, text)
        return
    report_path = run / "report.md"
    if not report_path.is_file():
        raise ValueError(
            f"{run} has no report.md: not a finished run (a run writes it when its last "
            "stage ends; continue an unfinished one with --resume)"
        )
    title, body = report_path.read_text().split("\n", 1)
    figures = sorted(set(re.findall(r"\]\(figures/([^)]+)\)", body)))
    missing = [name for name in figures if not (run / "figures" / name).is_file()]
    if missing:
        raise ValueError(f"{run}/figures lacks {missing}, which its report.md shows")
    for name in figures:
        shutil.copyfile(run / "figures" / name, page.with_name(f"{page.stem}_{name}"))
        body = body.replace(f"](figures/{name})", f"]({page.stem}_{name})")
    made = f"Generated by `{command}` from the run directory; do not edit by hand."
    run_dir_lib.write_text(page, f"{title}\n\n{made}\n{body}")

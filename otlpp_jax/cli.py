"""The `otlpp` command. Subcommands grow with the project; each validates its arguments before
any compilation starts."""

import argparse
import shlex
import sys
from pathlib import Path


def _fidelity(args):
    """Print the surrogate-vs-real-HFO table (Markdown) of every cell of the reference file."""
    from surrogate import fidelity

    if args.episodes <= 0:
        raise SystemExit(f"--episodes must be positive, got {args.episodes}")
    import json
    from pathlib import Path

    from surrogate import fitted

    try:
        reference = fidelity.load_reference(args.reference or fidelity.REFERENCE_PATH)
    except ValueError as error:
        raise SystemExit(f"otlpp fidelity: {error}") from error
    rows = fidelity.measure(reference, args.episodes, args.seed)
    if args.page:
        import jax

        from surrogate import identification

        fit = json.loads(fitted.FIT_PATH.read_text())
        path = fidelity.POLICIES_PATH
        policies = json.loads(path.read_text()) if path.exists() else None
        meta, cells = identification.load()
        key = jax.random.key(args.seed)
        models = identification.style_models(key, [policy for _, policy in cells])
        identified = identification.measure(cells, key, models=models)
        ceilings = identification.ceiling(cells, key, models=models)
        section = identification.section(meta, identified, ceilings)
        Path(args.page).write_text(fidelity.page(reference, fit, policies, rows, section))
        print(f"wrote {args.page}")
        return
    print(fidelity.report(reference, {"surrogate": rows}), end="")


def _fit(args):
    """Fit the agent2d and helios styles and the defence to the real-HFO reference file."""
    from surrogate import fidelity, fit, fitted

    args.reference = args.reference or fidelity.REFERENCE_PATH
    args.out = args.out or fitted.FIT_PATH
    if Path(args.out).is_dir():
        raise SystemExit(
            f"--out {args.out} is a directory; give the fit file's path, e.g. "
            f"{Path(args.out) / 'fit.json'}"
        )
    for name in ("generations", "formation_iterations"):
        if getattr(args, name) < 0:
            raise SystemExit(f"--{name.replace('_', '-')} must be >= 0, got {getattr(args, name)}")
    for name in ("population", "episodes", "check_episodes", "check_seeds"):
        if getattr(args, name) <= 0:
            raise SystemExit(
                f"--{name.replace('_', '-')} must be positive, got {getattr(args, name)}"
            )
    if args.check_seeds > args.check_episodes:
        raise SystemExit(
            f"--check-seeds {args.check_seeds} is more than --check-episodes "
            f"{args.check_episodes}: each seed needs at least one episode"
        )
    settings = {}
    for setting in args.set:
        name, _, value = setting.partition("=")
        try:
            settings[name] = float(value)
        except ValueError:
            raise SystemExit(
                f"--set takes GROUP.FIELD=VALUE with a number, got {setting!r}"
            ) from None
    try:
        fit.start_groups(args.start)
    except ValueError as error:
        raise SystemExit(f"--start: {error}") from error
    try:
        fit.start_values(args.start, settings)
    except ValueError as error:
        raise SystemExit(f"--set: {error}") from error
    if args.identification_weight is None:
        args.identification_weight = fit.IDENTIFICATION_WEIGHT
    args.sigma = fit.SIGMA if args.sigma is None else args.sigma
    args.learning_rate = fit.LEARNING_RATE if args.learning_rate is None else args.learning_rate
    if args.identification_weight < 0:
        raise SystemExit(f"--identification-weight must be >= 0, got {args.identification_weight}")
    for name in ("sigma", "learning_rate"):
        if not getattr(args, name) > 0:
            raise SystemExit(
                f"--{name.replace('_', '-')} must be positive, got {getattr(args, name)}"
            )
    if args.scan_points < 2:
        raise SystemExit(f"--scan-points must be >= 2, got {args.scan_points}")
    unknown = [name for name in args.scan if name not in fit.field_names()]
    if unknown:
        raise SystemExit(
            f"--scan: unknown field {', '.join(unknown)}; valid: {', '.join(fit.field_names())}"
        )
    try:
        held = fit.expand_fields(args.hold)
    except ValueError as error:
        raise SystemExit(f"--hold: {error}") from error
    both = sorted(set(held) & set(args.scan))
    if both:
        raise SystemExit(
            f"--hold and --scan both name {', '.join(both)}: a held field is not scanned"
        )
    try:
        fidelity.load_reference(args.reference)
    except ValueError as error:
        raise SystemExit(f"otlpp fit: {error}") from error
    # The file is written after the whole search: its folder must be there before it.
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fit.run(
        args.reference,
        args.out,
        args.generations,
        args.population,
        args.episodes,
        args.check_episodes,
        args.seed,
        args.formation_iterations,
        args.scan,
        args.scan_points,
        held,
        args.check_seeds,
        args.command_line,
        args.start,
        args.identification_weight,
        args.sigma,
        args.learning_rate,
        settings,
    )


def _render(args):
    """Play one episode of the surrogate with a fixed policy and draw it."""
    import jax

    import surrogate
    from surrogate import calibration, render

    if args.policy not in calibration.POLICIES:
        raise SystemExit(f"unknown --policy {args.policy!r}; valid: {sorted(calibration.POLICIES)}")
    try:
        env, params = surrogate.make(args.style)
    except ValueError as error:
        raise SystemExit(str(error)) from error
    states, status = render.record_episode(
        jax.random.key(args.seed), env, params, calibration.POLICIES[args.policy]
    )
    path = render.render(states, args.out, status, trails=args.out.endswith(".png"))
    print(f"{status.name} after {states.pos.shape[0]} steps -> {path}")


def _report(args):
    """Write a finished run's report as a docs page."""
    from otlpp_jax.experiments import report

    try:
        report.write_page(args.run_dir, args.page, args.command_line)
    except ValueError as error:
        raise SystemExit(f"otlpp report: {error}") from error
    print(f"wrote {args.page}")


def _reproduce(args):
    """The paper's protocol on the surrogate into a run directory (see experiments.reproduce)."""
    from otlpp_jax.experiments import config as config_lib

    try:
        overrides = config_lib.load_overrides(args.config) if args.config else {}
        overrides = config_lib.merge(overrides, config_lib.parse_overrides(args.set))
        if args.seeds is not None:
            overrides["seeds"] = args.seeds
        if args.unseen is not None:
            overrides["unseen"] = args.unseen
        if args.teammates is not None:
            overrides["teammates"] = args.teammates.split(",")
        config = config_lib.resolve(args.preset, overrides)
        if args.resume and args.force:
            raise ValueError("pass --resume or --force, not both")
    except ValueError as error:
        raise SystemExit(f"otlpp reproduce: {error}") from error

    from otlpp_jax.experiments import reproduce, sharding

    sharding.initialize()
    try:
        run = reproduce.run(
            config, args.out, resume=args.resume, force=args.force, stop_after=args.stop_after
        )
    except ValueError as error:
        raise SystemExit(f"otlpp reproduce: {error}") from error
    except KeyboardInterrupt as interrupt:
        raise SystemExit(
            f"interrupted; continue with: otlpp reproduce ... --out {args.out} --resume"
        ) from interrupt
    if args.stop_after != "methods":
        print(f"stopped after {args.stop_after}: {run.path}; continue with --resume")
        return
    print(f"report: {run / 'report.md'}")


def main(argv=None):
    parser = argparse.ArgumentParser(prog="otlpp", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)

    fidelity = commands.add_parser("fidelity", help="surrogate vs real HFO, every reference cell")
    fidelity.add_argument("--reference", default=None, help="real-HFO data file (committed)")
    fidelity.add_argument("--episodes", type=int, default=2000, help="surrogate episodes a cell")
    fidelity.add_argument("--seed", type=int, default=0)
    fidelity.add_argument(
        "--page", default=None, help="write the docs page (data files + this measurement)"
    )
    fidelity.set_defaults(run=_fidelity)

    fitting = commands.add_parser("fit", help="fit the surrogate to the real-HFO data file")
    fitting.add_argument("--reference", default=None, help="real-HFO data file (committed)")
    fitting.add_argument("--out", default=None, help="the fit file (the committed one)")
    fitting.add_argument("--generations", type=int, default=16, help="of the search (0: none)")
    fitting.add_argument(
        "--formation-iterations",
        type=int,
        default=3,
        help="of the formations' fixed point (0: the start's formations, unmeasured)",
    )
    fitting.add_argument("--population", type=int, default=24)
    fitting.add_argument("--episodes", type=int, default=128, help="per cell and candidate")
    fitting.add_argument("--check-episodes", type=int, default=2000, help="before/after check")
    fitting.add_argument(
        "--check-seeds",
        type=int,
        default=4,
        help="the check's episodes split over this many seeds; the held-out cells' loss may "
        "rise by at most one standard error over them",
    )
    fitting.add_argument("--seed", type=int, default=0)
    fitting.add_argument(
        "--identification-weight",
        type=float,
        default=None,
        help="weight of the real teammates' identification in the loss (0: outcomes only; "
        "default surrogate.fit.IDENTIFICATION_WEIGHT)",
    )
    fitting.add_argument(
        "--sigma",
        type=float,
        default=None,
        help="the search's perturbation, in units of each field's box "
        "(default surrogate.fit.SIGMA)",
    )
    fitting.add_argument(
        "--learning-rate",
        type=float,
        default=None,
        help="the search's Adam step (default surrogate.fit.LEARNING_RATE)",
    )
    fitting.add_argument(
        "--scan",
        action="append",
        default=[],
        metavar="GROUP.FIELD",
        help="scan this fitted field across its box before the search (repeatable), "
        "e.g. helios.shot_safety",
    )
    fitting.add_argument("--scan-points", type=int, default=5, help="values a scanned field tries")
    fitting.add_argument(
        "--hold",
        action="append",
        default=[],
        metavar="GROUP[.FIELD]",
        help="keep this fitted field, or every field of this group, where the search starts "
        "(repeatable), e.g. defense",
    )
    fitting.add_argument(
        "--start",
        default="designed",
        help="where the search begins: designed (the styles as designed), shipped (the "
        "committed fit) or the path of a fit file (`--out`'s, accepted or not: its candidate)",
    )
    fitting.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="GROUP.FIELD=VALUE",
        help="begin with this fitted field at this value (repeatable), e.g. "
        "agent2d.self_pass_distance=25; the scan and the search move it from there",
    )
    fitting.set_defaults(run=_fit)

    draw = commands.add_parser("render", help="draw one surrogate episode (.gif, .png or a dir)")
    draw.add_argument("--style", default="agent2d")
    draw.add_argument("--policy", default="scripted")
    draw.add_argument("--seed", type=int, default=0)
    draw.add_argument("--out", default="episode.gif")
    draw.set_defaults(run=_render)

    from hfo_bridge.cli import add_commands as add_hfo_commands

    add_hfo_commands(commands)

    study = commands.add_parser(
        "reproduce", help="the paper's protocol on the surrogate: library, OTLPP, report"
    )
    study.add_argument("--preset", default="demo", help="demo, quick or paper (default demo)")
    study.add_argument("--seeds", type=int, help="runs per method and teammate")
    study.add_argument("--unseen", type=int, help="extra random teammates (surrogate.random_style)")
    study.add_argument("--teammates", help="comma-separated library styles (default all five)")
    study.add_argument("--config", help="a JSON file of config overrides")
    study.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override (dqn.x=...)"
    )
    study.add_argument("--out", required=True, help="the run directory")
    study.add_argument("--resume", action="store_true", help="continue the run in --out")
    study.add_argument("--force", action="store_true", help="discard the run in --out")
    study.add_argument(
        "--stop-after",
        default="methods",
        help="end after this stage: library, cross_play, identification or methods (all)",
    )
    study.set_defaults(run=_reproduce)

    page = commands.add_parser(
        "report",
        help="a finished run's report.md (reproduce or reproduce-hfo), or a bench JSON, as a "
        "docs page",
    )
    page.add_argument("run_dir", metavar="RUN_DIR", help="the run directory, or a bench.json")
    page.add_argument("--page", required=True, help="the .md to write; figures go beside it")
    page.set_defaults(run=_report)

    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(argv)
    args.command_line = "otlpp " + shlex.join(argv)  # what data files record as their maker
    args.run(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())

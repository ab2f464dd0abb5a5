"""The `otlpp` command. Subcommands grow with the project; each validates its arguments before
any compilation starts."""

import argparse
import sys


def _fidelity(args):
    """Print the surrogate-vs-real-HFO table (Markdown) for the agent2d style."""
    import surrogate
    from surrogate import calibration

    if args.episodes <= 0:
        raise SystemExit(f"--episodes must be positive, got {args.episodes}")
    env, params = surrogate.make("agent2d")
    outcomes = list(calibration.OUTCOMES)
    print("| agent policy | source | episodes | " + " | ".join(outcomes) + " | cycles/episode |")
    print("|---" * (len(outcomes) + 4) + "|")
    for policy, reference in calibration.HFO_REFERENCE.items():
        measured = calibration.outcomes(
            env, params, policy, num_episodes=args.episodes, seed=args.seed
        )
        for source, row in (("real HFO", reference), ("surrogate", measured)):
            cells = " | ".join(f"{row[o]:.2f}" for o in outcomes)
            print(f"| {policy} | {source} | {row['episodes']} | {cells} | {row['cycles']:.0f} |")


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
        run = reproduce.run(config, args.out, resume=args.resume, force=args.force)
    except ValueError as error:
        raise SystemExit(f"otlpp reproduce: {error}") from error
    except KeyboardInterrupt as interrupt:
        raise SystemExit(
            f"interrupted; continue with: otlpp reproduce ... --out {args.out} --resume"
        ) from interrupt
    print(f"report: {run / 'report.md'}")


def main(argv=None):
    parser = argparse.ArgumentParser(prog="otlpp", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)

    fidelity = commands.add_parser("fidelity", help="surrogate vs real HFO outcome table")
    fidelity.add_argument("--episodes", type=int, default=500)
    fidelity.add_argument("--seed", type=int, default=0)
    fidelity.set_defaults(run=_fidelity)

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
    study.set_defaults(run=_reproduce)

    args = parser.parse_args(argv)
    args.run(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())

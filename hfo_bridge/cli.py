"""The `otlpp` subcommands that play in real HFO: `validate` and `calibrate`.

Every argument is checked (HFO install, teammate, library, ports, run directory) before any
server starts; errors name the bad value and the valid ones.
"""

import json
import os
from pathlib import Path

from hfo_bridge import launcher


def _hfo_root(args):
    return args.hfo_root or os.environ.get("HFO_ROOT")


def _validate(args):
    from hfo_bridge import validate

    args.hfo_root = _hfo_root(args)
    launcher.exit_on_sigterm()
    try:
        validate.validate(args)
    except (launcher.HFOError, validate.RunError, ImportError) as error:
        raise SystemExit(f"otlpp validate: {error}") from error


def _calibrate(args):
    """The calibration policies in the surrogate and in real HFO, side by side."""
    import surrogate
    from hfo_bridge.calibrate import play_hfo
    from hfo_bridge.validate import summarize
    from surrogate import calibration

    launcher.exit_on_sigterm()
    try:
        root = launcher.check_root(_hfo_root(args))
        launcher.load_hfo_module(root)
    except launcher.HFOError as error:
        raise SystemExit(f"otlpp calibrate: {error}") from error
    policies = args.policies or list(calibration.POLICIES)
    unknown = [p for p in policies if p not in calibration.POLICIES]
    if unknown:
        raise SystemExit(f"unknown --policies {unknown}; valid: {sorted(calibration.POLICIES)}")
    if args.episodes <= 0:
        raise SystemExit(f"--episodes must be positive, got {args.episodes}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env, params = surrogate.make("agent2d")
    names = {status.name: name for name, status in calibration.OUTCOMES.items()}
    outcomes = list(calibration.OUTCOMES)
    lines = [
        "| agent policy | source | episodes | " + " | ".join(outcomes) + " | cycles/episode |",
        "|---" * (len(outcomes) + 4) + "|",
    ]
    rows = {}
    for name in policies:
        records = play_hfo(root, calibration.POLICIES[name], args.episodes, seed=args.seed, out=out)
        real = summarize(records)
        rows[name] = {
            "real HFO": {
                **{names[k]: v for k, v in real["outcomes"].items()},
                "episodes": real["episodes"],
                "cycles": real["cycles_per_episode"],
                "steps": real["steps_per_episode"],
            },
            "surrogate": calibration.outcomes(
                env, params, name, num_episodes=args.episodes, seed=args.seed
            ),
        }
        for source, row in rows[name].items():
            cells = " | ".join(f"{row[o]:.2f}" for o in outcomes)
            lines.append(
                f"| {name} | {source} | {row['episodes']} | {cells} | {row['cycles']:.0f} |"
            )
    text = "\n".join(lines) + "\n"
    (out / "calibration.md").write_text(text)
    (out / "calibration.json").write_text(json.dumps(rows, indent=2) + "\n")
    print(text)


def add_commands(commands):
    """Add `validate` and `calibrate` to the `otlpp` subparsers."""
    hfo_help = "HFO install (default: $HFO_ROOT)"
    run = commands.add_parser("validate", help="play a method in real HFO and report")
    run.add_argument("--hfo-root", default=None, help=hfo_help)
    run.add_argument("--teammate", default="base", help="base or helios")
    run.add_argument("--library", required=True, help="a saved otlpp_jax.library directory")
    run.add_argument("--method", default="policy", help="plastic, otlpp, scratch or policy")
    run.add_argument("--policy", default=None, help="library entry for --method policy")
    run.add_argument("--episodes", type=int, default=200)
    run.add_argument("--out", required=True, help="run directory")
    run.add_argument("--resume", action="store_true", help="continue the run in --out")
    run.add_argument("--workers", type=int, default=1, help="servers at once (distinct ports)")
    run.add_argument("--ray-address", default=None, help="fan out to a Ray cluster")
    run.add_argument("--port", type=int, default=None, help="server port P (uses P..P+2)")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--identify-games", type=int, default=25, help="OTLPP's identification")
    run.add_argument(
        "--checkpoint-every", type=int, default=10, help="episodes between learner checkpoints"
    )
    run.set_defaults(run=_validate)

    cal = commands.add_parser("calibrate", help="fixed policies: surrogate vs real HFO")
    cal.add_argument("--hfo-root", default=None, help=hfo_help)
    cal.add_argument("--policies", nargs="*", default=None, help="noop, scripted, random")
    cal.add_argument("--episodes", type=int, default=200)
    cal.add_argument("--seed", type=int, default=0)
    cal.add_argument("--out", default="runs/calibrate")
    cal.set_defaults(run=_calibrate)

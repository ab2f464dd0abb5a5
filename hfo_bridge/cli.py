"""The `otlpp` subcommands that play in real HFO: `validate`, `calibrate`, `policy-fidelity`
and `reproduce-hfo`.

Every argument is checked (HFO install, teammate, library, ports, run directory) before any
server starts; errors name the bad value and the valid ones.
"""

import importlib
import os

from hfo_bridge import launcher
from hfo_bridge.link import ChildStartError


def _hfo_root(args):
    return args.hfo_root or os.environ.get("HFO_ROOT")


def _in_real_hfo(name, module, function):
    """A subcommand that plays in real HFO: `module.function(args)` with the install from
    --hfo-root or $HFO_ROOT, servers stopped on SIGTERM, and its errors (bad input, a failed
    server, a child that failed while starting) as one line naming the command."""

    def run(args):
        args.hfo_root = _hfo_root(args)
        launcher.exit_on_sigterm()
        try:
            getattr(importlib.import_module(f"hfo_bridge.{module}"), function)(args)
        except (launcher.HFOError, ChildStartError, ValueError, ImportError) as error:
            raise SystemExit(f"otlpp {name}: {error}") from error

    return run


def add_commands(commands):
    """Add the real-HFO subcommands to the `otlpp` subparsers."""
    hfo_help = "HFO install (default: $HFO_ROOT)"
    game_logs_help = (
        "rcssserver's game and command logs and the agent's own, under OUT/.../game_logs "
        "(hfo_bridge.game_log reads them; about 35 MB per 100 episodes)"
    )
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
    run.add_argument("--game-logs", action="store_true", help=game_logs_help)
    run.set_defaults(run=_in_real_hfo("validate", "validate", "validate"))

    cal = commands.add_parser(
        "calibrate", help="fixed policies in real HFO: the surrogate's reference data"
    )
    cal.add_argument("--hfo-root", default=None, help=hfo_help)
    cal.add_argument("--teammates", nargs="+", default=["base", "helios"], help="base, helios")
    cal.add_argument(
        "--policies", nargs="+", default=None, help="of surrogate.calibration.POLICIES (all)"
    )
    cal.add_argument("--episodes", type=int, default=1000, help="per teammate and policy")
    cal.add_argument("--workers", type=int, default=2, help="servers at once")
    cal.add_argument("--seed", type=int, default=0)
    cal.add_argument("--out", default="runs/calibrate", help="run directory (a run per cell)")
    cal.add_argument("--resume", action="store_true", help="continue the runs in --out")
    cal.add_argument("--write-reference", default=None, help="also write the reference here")
    cal.add_argument("--hfo-commit", default=None, help="HFO's commit (default: git in root)")
    cal.add_argument(
        "--transitions",
        action="store_true",
        help="keep every in-trial (s, s') and write OUT/hfo_transitions.npz (identification)",
    )
    cal.add_argument("--write-transitions", default=None, help="also write the pairs here")
    cal.add_argument("--game-logs", action="store_true", help=game_logs_help)
    cal.set_defaults(run=_in_real_hfo("calibrate", "calibrate", "calibrate"))

    study = commands.add_parser(
        "reproduce-hfo", help="the paper's study in real HFO with a surrogate-learned library"
    )
    study.add_argument("--hfo-root", default=None, help=hfo_help)
    study.add_argument("--library", required=True, help="a library learned on the surrogate")
    study.add_argument("--preset", default="hfo-quick", help="hfo-tiny, hfo-quick or hfo-paper")
    study.add_argument("--teammates", default=None, help="comma-separated (default base,helios)")
    study.add_argument("--seeds", type=int, default=None, help="runs per method and teammate")
    study.add_argument(
        "--set", action="append", metavar="KEY=VALUE", help="override a study key (repeatable)"
    )
    study.add_argument("--workers", type=int, default=2, help="cells at once, a server each")
    study.add_argument("--ray-address", default=None, help="a cell per Ray task")
    study.add_argument("--out", required=True, help="the study directory")
    study.add_argument("--resume", action="store_true", help="continue the study in --out")
    study.add_argument("--force", action="store_true", help="discard the study in --out")
    study.set_defaults(run=_in_real_hfo("reproduce-hfo", "study", "reproduce_hfo"))

    check = commands.add_parser(
        "policy-fidelity", help="a surrogate-learned library in real HFO, and identification"
    )
    check.add_argument("--hfo-root", default=None, help=hfo_help)
    check.add_argument("--library", required=True, help="a library learned on the surrogate")
    check.add_argument("--teammates", nargs="+", default=["base", "helios"], help="base, helios")
    check.add_argument("--entries", nargs="+", default=None, help="default: the counterparts")
    check.add_argument("--episodes", type=int, default=300, help="real episodes a cell")
    check.add_argument("--surrogate-episodes", type=int, default=2000)
    check.add_argument("--identify-runs", type=int, default=10, help="PLASTIC runs a teammate")
    check.add_argument("--identify-games", type=int, default=25, help="games a PLASTIC run")
    check.add_argument("--workers", type=int, default=2, help="servers at once")
    check.add_argument("--seed", type=int, default=0)
    check.add_argument("--out", default="runs/policy_fidelity", help="run directory")
    check.add_argument("--resume", action="store_true", help="continue the runs in --out")
    check.add_argument("--write-data", default=None, help="also write the data file here")
    check.add_argument("--hfo-commit", default=None, help="HFO's commit (default: git in root)")
    check.set_defaults(run=_in_real_hfo("policy-fidelity", "policy_fidelity", "run"))

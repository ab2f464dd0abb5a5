"""Fixed agent policies in real HFO (`otlpp calibrate` plays the surrogate's calibration
policies here and in the surrogate, so the surrogate's fidelity is a measured figure).

A policy maps (key, 24 HFO features) to a task action, as in `surrogate.calibration`.
"""

from hfo_bridge import agents, launcher
from hfo_bridge.validate import run_episodes


def play_hfo(hfo_root, policy, episodes, teammate="base", seed=0, out="."):
    """Episode records of a fixed `policy` in real HFO (the server replaced if it dies)."""
    spec = {
        "hfo_root": str(launcher.check_root(hfo_root)),
        "teammate": teammate,
        "seed": seed,
        "out": str(out),
    }
    records = []
    agent = agents.FunctionAgent(policy, seed)
    run_episodes(spec, range(episodes), agent=agent, on_record=records.append)
    return records

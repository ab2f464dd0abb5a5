"""A run directory: its config, finished units' results and the table files, written safely.

Layout: `config.json` (the resolved config), `units/<stage>/<name>.json` (each finished unit's
rows, written once), `resume/` (the latest chunk checkpoint of unfinished units),
`checkpoints/` (final train states), `library/` (the learned library), `metrics.{json,csv}`,
`identification.{json,csv}`, `cross_play.{json,csv}`, `beliefs.npz`, `report.md`, `figures/`.
Every file is written to a temporary name and renamed, so an interrupted write loses nothing.
"""

import csv
import io
import json
import os
import pathlib
import shutil

CONFIG = "config.json"


class RunDir:
    """Paths and atomic reads/writes inside one run directory."""

    def __init__(self, path):
        self.path = pathlib.Path(path)

    def __truediv__(self, name):
        return self.path / name

    def unit_path(self, stage, name):
        return self.path / "units" / stage / f"{name}.json"

    def finished(self, stage, name):
        """The rows of a finished unit, or None if it has not finished."""
        path = self.unit_path(stage, name)
        return json.loads(path.read_text()) if path.exists() else None

    def finish(self, stage, name, rows):
        write_text(self.unit_path(stage, name), json.dumps(rows))

    def rows(self, stage):
        """Every finished unit's rows of `stage`, in name order."""
        folder = self.path / "units" / stage
        paths = sorted(folder.glob("*.json")) if folder.exists() else []
        return [row for path in paths for row in json.loads(path.read_text())]

    def write_table(self, name, rows):
        """`name.json` and `name.csv` with one row per dict (columns of the first row)."""
        write_text(self.path / f"{name}.json", json.dumps(rows, indent=1))
        buffer = io.StringIO()
        if rows:
            writer = csv.DictWriter(buffer, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        write_text(self.path / f"{name}.csv", buffer.getvalue())


def write_text(path, text):
    """Write `text` to `path` atomically (a temporary sibling, then a rename)."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_text(text)
    os.replace(temporary, path)


def prepare(path, config, resume=False, force=False):
    """The RunDir for `config` at `path`, checked before any work starts.

    A new or empty directory starts a run. A directory holding a run continues it with
    `resume` (only the same config), or is discarded with `force`; otherwise ValueError, and
    nothing in it is touched. A non-empty directory that is not a run is never touched.
    """
    path = pathlib.Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"--out {path} exists and is not a directory")
    saved_path = path / CONFIG
    if path.exists() and any(path.iterdir()):
        if not saved_path.exists():
            raise ValueError(
                f"--out {path} is not empty and holds no {CONFIG}: not a run directory; "
                "choose another --out (it is left untouched)"
            )
        saved = json.loads(saved_path.read_text())
        wanted = json.loads(json.dumps(config.to_json()))
        if force:
            shutil.rmtree(path)
        elif resume:
            if saved != wanted:
                raise ValueError(
                    f"--resume: {path} holds a run with a different config "
                    f"({differences(saved, wanted)}); resume it with its own config, or pass "
                    "--force to discard it"
                )
            return RunDir(path)
        else:
            same = (
                "the same config"
                if saved == wanted
                else (f"a different config ({differences(saved, wanted)})")
            )
            raise ValueError(
                f"--out {path} holds a run with {same}; pass --resume to continue it or "
                "--force to discard it (nothing was changed)"
            )
    elif resume:
        raise ValueError(f"--resume: {path} holds no run to resume")
    run = RunDir(path)
    write_text(run / CONFIG, json.dumps(config.to_json(), indent=1))
    return run


def differences(saved, wanted, prefix=""):
    """`key: saved -> wanted` for every differing (nested) key."""
    changes = []
    for key in sorted(set(saved) | set(wanted)):
        a, b = saved.get(key), wanted.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            changes.append(differences(a, b, f"{prefix}{key}."))
        elif a != b:
            changes.append(f"{prefix}{key}: {a!r} -> {b!r}")
    return ", ".join(c for c in changes if c)

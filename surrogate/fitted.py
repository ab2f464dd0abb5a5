"""The committed fit of the surrogate to real HFO (`data/fitted.json`, written by `otlpp fit`)."""

import json
from pathlib import Path

FIT_PATH = Path(__file__).parent / "data" / "fitted.json"


def values(path=FIT_PATH):
    """{group: {field: value}} of the fit: groups are style names and "defense". Without a
    fit file the surrogate is as designed ({})."""
    path = Path(path)
    if not path.exists():
        return {}
    return json.loads(path.read_text())["values"]

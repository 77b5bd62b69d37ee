"""Named landmarks as JSON: ``{"name": vertex_index}`` or ``{"name": {"triangle": t, "barycentric": [a, b, c]}}``."""
from __future__ import annotations

import json
from pathlib import Path

__all__ = ["read_landmarks"]


def read_landmarks(path) -> dict:
    """Read a landmark file -> dict name -> int vertex index or (triangle int, [a, b, c] floats).

    ValueError naming the file and the landmark for anything else (not an object, a negative or
    non-integer index, a point without exactly the keys ``triangle`` and ``barycentric``, or
    barycentric coordinates that are not 3 numbers >= 0 summing to 1). Ranges are checked against the
    mesh by :func:`warpwave.correspondence.transfer`.
    """
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{p}: cannot read landmarks ({err})") from None
    if not isinstance(data, dict) or not data:
        raise ValueError(f"{p}: landmarks must be a non-empty JSON object name -> vertex index or point")
    out = {}
    for name, value in data.items():
        out[name] = _landmark(p, name, value)
    return out


def _landmark(p: Path, name: str, value):
    if isinstance(value, int) and not isinstance(value, bool):
        if value < 0:
            raise ValueError(f"{p}: landmark {name!r} has a negative vertex index {value}")
        return value
    if isinstance(value, dict):
        if set(value) != {"triangle", "barycentric"}:
            raise ValueError(f"{p}: landmark {name!r} must be a vertex index or "
                             f"{{'triangle': t, 'barycentric': [a, b, c]}}, got keys {sorted(value)}")
        t, b = value["triangle"], value["barycentric"]
        if isinstance(t, bool) or not isinstance(t, int) or t < 0:
            raise ValueError(f"{p}: landmark {name!r} has triangle {t!r}; expected an index >= 0")
        if (not isinstance(b, list) or len(b) != 3 or not all(isinstance(c, (int, float)) and not isinstance(c, bool)
                                                             for c in b)
                or min(b) < 0 or abs(sum(b) - 1) > 1e-6):
            raise ValueError(f"{p}: landmark {name!r} has barycentric {b!r}; expected 3 numbers >= 0 summing to 1")
        return (t, [float(c) for c in b])
    raise ValueError(f"{p}: landmark {name!r} is {value!r}; expected a vertex index or a triangle point")

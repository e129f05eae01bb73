"""Files replaced whole: a reader polling for a file never sees half of it."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any


def replace_json(path: Path, data: Any, *, indent: int | None = None) -> None:
    """Write `data` as JSON beside `path`, then rename it into place (OSError if either fails)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=indent, ensure_ascii=False, allow_nan=False) + "\n", encoding="utf-8")
    os.replace(tmp, path)

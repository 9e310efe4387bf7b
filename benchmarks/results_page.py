"""benchmarks/results.md: each benchmark replaces its own "## ..." section and leaves the others alone."""

from __future__ import annotations

import re
from pathlib import Path


def write_section(path: Path, text: str) -> None:
    """Replace the section of `path` whose heading is `text`'s first line (or append it), keeping the rest."""
    heading = text.splitlines()[0]
    body = path.read_text() if path.exists() else "# Benchmark results\n"
    text = text.rstrip("\n") + "\n"
    match = re.search(rf"^{re.escape(heading)}\n.*?(?=^## |\Z)", body, flags=re.S | re.M)
    if match:
        body = body[:match.start()] + text + ("\n" if match.end() < len(body) else "") + body[match.end():]
    else:
        body = body.rstrip("\n") + "\n\n" + text
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(body)

"""Write constraints.txt: the exact versions in this venv of what neucomp[test,lighting] needs.

``make constraints`` runs it with the venv's python after a change of
pyproject.toml has been installed and tested.  It walks the requirements in
pyproject.toml (``[project] dependencies`` and the ``test`` and ``lighting``
extras) through the installed distributions' metadata, so the file holds the
whole dependency closure and nothing that was installed by hand.  ``make setup``
installs with ``pip install -c constraints.txt``.

A local version label (torch's ``+cpu``) is dropped: ``==2.13.0`` accepts the
CPU build and the plain one alike, whichever index provides torch.
"""
from __future__ import annotations

import argparse
import importlib.metadata as md
import sys
import tomllib
from pathlib import Path

from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]
HEADER = """\
# Exact versions of everything neucomp[test,lighting] installs, as tested.
# Generated from .venv by tools/freeze_constraints.py (make constraints); make setup
# installs with `pip install -c constraints.txt -e '.[test]'`.  pyproject.toml keeps the
# compatible ranges.
"""


def top_requirements(pyproject: Path = ROOT / "pyproject.toml",
                     extras: tuple[str, ...] = ("test", "lighting")) -> list[Requirement]:
    """The project's own requirements: its dependencies and those of ``extras``."""
    project = tomllib.loads(pyproject.read_text())["project"]
    lines = list(project["dependencies"])
    for extra in extras:
        lines += project["optional-dependencies"][extra]
    return [Requirement(line) for line in lines]


def closure(requirements: list[Requirement]) -> dict[str, md.Distribution]:
    """Installed distributions needed by ``requirements``, by canonical name."""
    env = default_environment()
    found: dict[str, md.Distribution] = {}
    todo = [(r.name, set(r.extras)) for r in requirements if r.marker is None or r.marker.evaluate(env)]
    seen: set[tuple[str, frozenset]] = set()
    while todo:
        name, wanted = todo.pop()
        key = (canonicalize_name(name), frozenset(wanted))
        if key in seen:
            continue
        seen.add(key)
        try:
            dist = md.distribution(name)
        except md.PackageNotFoundError:
            continue            # a requirement for another platform or Python
        found.setdefault(canonicalize_name(dist.metadata["Name"]), dist)
        for line in dist.requires or ():
            req = Requirement(line)
            if req.marker is not None and not any(req.marker.evaluate({**env, "extra": e})
                                                  for e in (wanted or {""})):
                continue
            todo.append((req.name, set(req.extras)))
    return found


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--output", type=Path, default=ROOT / "constraints.txt")
    args = ap.parse_args(argv)
    lines = []
    for name, dist in sorted(closure(top_requirements()).items()):
        version = dist.version.split("+", 1)[0]
        lines.append(f"{dist.metadata['Name']}=={version}\n")
    text = HEADER + "".join(lines)
    if args.output.is_file() and args.output.read_text() == text:
        print(f"{args.output}: unchanged ({len(lines)} packages)", file=sys.stderr)
        return 0        # not rewritten: make setup would otherwise reinstall for nothing
    args.output.write_text(text)
    print(f"{args.output}: {len(lines)} packages", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""What is wrong with a mesh file that trimesh could not read, in one line naming it
(the OBJ line at fault, the face count a header states): the diagnostics of
:func:`renderer.objects.load_object`.
"""
from __future__ import annotations

import re
from pathlib import Path




def _unreadable(label: str, path: Path, suffix: str, exc: Exception | None) -> str:
    """One line naming the file and what is wrong with it: the first bad line
    of an OBJ, else what the parser said (never a bare IndexError)."""
    what = _obj_problem(path) if suffix == ".obj" else None
    if what is None and (exc is None or isinstance(exc, IndexError)):
        what = "an index is out of range or the data is cut short (a corrupt or truncated file)"
    if what is None:
        what = f"{type(exc).__name__}: {exc}"
    return f"{label}: cannot read {suffix[1:].upper()} file: {what}"


def _obj_problem(path: Path) -> str | None:
    """The first line of an OBJ file that no parser can make sense of (a face
    index out of range or 0, a vertex with too few or non-numeric
    coordinates), or None.  Read only when loading failed."""
    counts = {"v": 0, "vt": 0, "vn": 0}
    faces = []
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            for n, line in enumerate(f, 1):
                parts = line.split("#", 1)[0].split()
                if not parts:
                    continue
                key = parts[0]
                if key in counts:
                    need = 3 if key != "vt" else 1
                    if len(parts) - 1 < need:
                        return f"line {n}: {key} {' '.join(parts[1:])!r} has {len(parts) - 1} of {need} " \
                               f"coordinates (a truncated file?)"
                    try:
                        [float(x) for x in parts[1:]]
                    except ValueError:
                        return f"line {n}: {line.strip()[:60]!r} is not numbers"
                    counts[key] += 1
                elif key == "f":
                    faces.append((n, parts[1:], dict(counts)))
    except OSError as exc:
        return f"cannot read it ({exc.strerror or exc})"
    names = ("v", "vt", "vn")
    for n, corners, before in faces:
        if len(corners) < 3:
            return f"line {n}: a face needs 3 corners, this one has {len(corners)} (a truncated file?)"
        for corner in corners:
            for k, tok in enumerate(corner.split("/")[:3]):
                if tok == "" and k > 0:
                    continue
                what = ("vertex", "texture coordinate", "normal")[k]
                try:
                    i = int(tok)
                except ValueError:
                    return f"line {n}: face corner {corner!r} is not an index"
                have = counts[names[k]] if i > 0 else before[names[k]]
                if i == 0 or abs(i) > have:
                    if i == 0:
                        return f"line {n}: face refers to {what} 0, but OBJ indices start at 1"
                    plural = what if have == 1 else ("vertices", "texture coordinates", "normals")[k]
                    return f"line {n}: face refers to {what} {i}, but the file has {have} {plural}"
    return None


def _too_many_faces(label: str, count: int, cap: int, face_budget, how: str) -> str:
    budget = f" (now {face_budget:,})" if face_budget is not None else ""
    return (f"{label}: {how} {count:,} faces, more than the {cap:,} an import reads (max_faces); "
            f"a mesh this large takes minutes and gigabytes to load. Decimate the file first, or raise "
            f"max_faces and let the object node's face_budget{budget} simplify it to that many faces on import")


def _stated_face_count(path: Path, suffix: str, cap: int) -> int | None:
    """The face count a file states before its data (PLY, OFF, binary STL;
    OBJ: its face lines, counted, a lower bound), or None when it states
    none or cannot hold more than ``cap`` faces by its size.  Best effort:
    anything unexpected is left to the parser."""
    try:
        size = path.stat().st_size
        if suffix == ".stl":
            if size < 84:
                return None
            with open(path, "rb") as fh:
                head = fh.read(84)
            n = int.from_bytes(head[80:84], "little")
            if size == 84 + 50 * n:            # binary STL
                return n
            return None if size < cap * 60 else _count_lines(path, b"endfacet")   # ASCII: ~ 200 bytes a facet
        if suffix == ".ply":
            with open(path, "rb") as fh:
                head = fh.read(65536)
            end = head.find(b"end_header")
            m = re.search(rb"^element\s+face\s+(\d+)", head[:end if end >= 0 else None], re.MULTILINE)
            return int(m.group(1)) if m else None
        if suffix == ".off":
            with open(path, "rb") as fh:
                head = fh.read(4096).decode("ascii", "replace")
            tokens = []
            for line in head.splitlines():
                line = line.split("#", 1)[0].strip()
                if line:
                    tokens.extend(line.split())
                if len(tokens) >= 4:
                    break
            if tokens and tokens[0].upper().endswith("OFF"):
                tokens = tokens[1:]
            return int(tokens[1]) if len(tokens) >= 2 and tokens[1].isdigit() else None
        if suffix == ".obj":
            # a face line is at least 8 bytes ("f 1 2 3\n")
            return None if size <= cap * 8 else _count_lines(path, b"f ", b"f\t")
    except (OSError, ValueError):
        return None
    return None


def _count_lines(path: Path, *starts: bytes) -> int:
    """Lines of a file that start with one of ``starts`` (read in chunks)."""
    count = 0
    previous = b"\n"
    with open(path, "rb") as fh:
        while True:
            chunk = fh.read(1 << 24)
            if not chunk:
                return count
            data = previous + chunk
            count += sum(data.count(b"\n" + s) for s in starts)
            # a line start split over two chunks: keep too few bytes to hold a whole one
            previous = data[-max(len(s) for s in starts):]

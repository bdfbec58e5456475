"""A small Wavefront OBJ reader that keeps the file's group structure: ``read_obj(path)``.

What it reads: ``v`` lines (the first three numbers; ``x y z [w]`` and MeshLab's ``x y z r g b``),
``f`` lines with ``v``, ``v/vt``, ``v/vt/vn`` and ``v//vn`` corners, negative (relative) indices
quads and n-gons (fan-triangulated from the first corner), ``g`` and ``o`` lines, CRLF line ends,
trailing spaces, ``\\`` line continuations and UTF-8 (else Latin-1) names. Texture coordinates
and normals are ignored, so corners that differ only in their ``vt``/``vn`` share one vertex;
a ``vn`` index that points past the file's normals is noted, not an error. ``usemtl``, ``s``,
``mtllib``, ``l``, ``p`` and free-form lines are ignored.

Groups: every ``g`` or ``o`` line starts a new group occurrence (so five ``g Cube`` lines are five
groups). A ``g`` line naming several groups (Maya's ``g leg4 leg leg2 leg3``: the faces belong to
all of them) is one occurrence named after its first name; the other names are kept in
``MeshSoup.group_aliases``. Faces before any ``g``/``o`` line belong to a group named after the
file.
"""

from __future__ import annotations

import os

import numpy as np

from repair_jax.data.cleaning import MeshSoup


def _decode(path: str) -> str:
    with open(path, "rb") as f:
        raw = f.read()
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def _logical_lines(text: str):
    """(line number, stripped line) with ``\\`` continuations joined and comments removed."""
    pending, start = "", 0
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.split("#", 1)[0].rstrip()
        if line.endswith("\\"):
            if not pending:
                start = number
            pending += line[:-1] + " "
            continue
        if pending:
            line, number, pending = pending + line, start, ""
        line = line.strip()
        if line:
            yield number, line


class _Reader:
    """The parsing state of one file (vertices so far, faces, groups)."""

    def __init__(self, path: str, default_name: str):
        self.path = path
        self.vertices: list[list[float]] = []
        self.faces: list[tuple[int, int, int]] = []
        self.face_group: list[int] = []
        self.names: list[str] = [default_name]
        self.aliases: list[tuple[str, ...]] = [()]  # the implicit group
        self.normals = 0
        self.max_normal_ref = 0
        self.polygons = 0

    def error(self, number: int, message: str) -> ValueError:
        return ValueError(f"{self.path}, line {number}: {message}")

    def vertex(self, number: int, fields: list[str]) -> None:
        if len(fields) < 3:
            raise self.error(number, f"a 'v' line needs 3 coordinates, got {len(fields)}")
        try:
            self.vertices.append([float(x) for x in fields[:3]])
        except ValueError:
            raise self.error(number, f"not a number in 'v {' '.join(fields)}'") from None

    def corner(self, number: int, token: str) -> int:
        parts = token.split("/")
        try:
            index = int(parts[0])
        except ValueError:
            raise self.error(number, f"not a vertex index: {token!r}") from None
        if len(parts) == 3 and parts[2]:
            try:
                self.max_normal_ref = max(self.max_normal_ref, abs(int(parts[2])))
            except ValueError:
                raise self.error(number, f"not a normal index: {token!r}") from None
        count = len(self.vertices)
        resolved = index - 1 if index > 0 else count + index
        if index == 0 or not 0 <= resolved < count:
            raise self.error(number, f"vertex index {index} out of range (1..{count} so far)")
        return resolved

    def face(self, number: int, fields: list[str]) -> None:
        corners = [self.corner(number, token) for token in fields]
        if len(corners) < 3:
            raise self.error(number, f"a face needs 3 corners, got {len(corners)}")
        self.polygons += len(corners) > 4
        for a, b in zip(corners[1:-1], corners[2:], strict=True):
            self.faces.append((corners[0], a, b))
            self.face_group.append(len(self.names) - 1)

    def group(self, keyword: str, fields: list[str]) -> None:
        names = tuple(fields) if keyword == "g" else (" ".join(fields),)
        names = names if names and names[0] else ("default",)
        self.names.append(names[0])
        self.aliases.append(names)


def read_obj(path) -> MeshSoup:
    """The triangles of an OBJ file with their group occurrences.

    Returns:
      a ``MeshSoup``: vertices ``[V, 3] float64`` as in the file, faces ``[F, 3] int64`` into
      them, ``face_group [F] int64`` into ``group_names`` (one entry per ``g``/``o`` occurrence,
      empty ones included), and ``notes`` on what was read leniently.
    Raises:
      ValueError: a malformed ``v`` or ``f`` line (the message gives the file and line number).
    """
    path = os.fspath(path)
    reader = _Reader(path, os.path.splitext(os.path.basename(path))[0])
    for number, line in _logical_lines(_decode(path)):
        keyword, *fields = line.split()
        if keyword == "v":
            reader.vertex(number, fields)
        elif keyword == "vn":
            reader.normals += 1
        elif keyword == "f":
            reader.face(number, fields)
        elif keyword in ("g", "o"):
            reader.group(keyword, fields)
    notes = []
    if reader.max_normal_ref > reader.normals:
        notes.append(
            f"faces reference normal {reader.max_normal_ref} but the file has {reader.normals} "
            "normals (normals ignored)"
        )
    if reader.polygons:
        notes.append(f"{reader.polygons} n-gons (over 4 corners) fan-triangulated")
    faces = np.asarray(reader.faces, dtype=np.int64).reshape(-1, 3)
    return MeshSoup(
        vertices=np.asarray(reader.vertices, dtype=np.float64).reshape(-1, 3),
        faces=faces,
        face_group=np.asarray(reader.face_group, dtype=np.int64),
        group_names=tuple(reader.names),
        group_aliases=tuple(reader.aliases),
        notes=tuple(notes),
    )

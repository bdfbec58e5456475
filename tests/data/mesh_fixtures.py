"""OBJ texts that reproduce the defects of meshes users bring, written by the tests themselves.

``ObjText`` accumulates ``v``/``vt``/``vn``/``f``/``g``/``o`` lines with global 1-based indices.
Boxes are axis-aligned, their quads wound counter-clockwise seen from outside (outward normals),
so each closed box has volume ``prod(hi - lo)`` and 12 triangles once welded.
"""

from __future__ import annotations

import numpy as np

# Box corners are indexed x + 2y + 4z (0 = low, 1 = high on each axis); the quads face outwards.
BOX_QUADS = ((0, 4, 6, 2), (1, 3, 7, 5), (0, 1, 5, 4), (2, 6, 7, 3), (0, 2, 3, 1), (4, 5, 7, 6))


def box_corners(lo, hi) -> np.ndarray:
    """``[8, 3]`` corners of the box ``lo..hi``, indexed ``x + 2y + 4z``."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return np.array([[(hi if (i >> a) & 1 else lo)[a] for a in range(3)] for i in range(8)])


class ObjText:
    """An OBJ file under construction."""

    def __init__(self):
        self.lines: list[str] = []
        self.count = 0  # vertices so far

    def line(self, text: str) -> ObjText:
        self.lines.append(text)
        return self

    def vertices(self, points, *, rgb: bool = False) -> int:
        """Append ``v`` lines (``x y z r g b`` when ``rgb``); return the first's 1-based index."""
        first = self.count + 1
        for p in np.asarray(points, float):
            extra = " 0.5 0.25 1" if rgb else ""
            self.lines.append(f"v {p[0]:.9g} {p[1]:.9g} {p[2]:.9g}{extra}")
        self.count += len(points)
        return first

    def v(self, points, *, rgb: bool = False) -> ObjText:
        """``vertices`` that returns the text, for chaining."""
        self.vertices(points, rgb=rgb)
        return self

    def box(self, lo, hi, *, split=False, invert=False, skip=(), rgb=False) -> ObjText:
        """A box; ``split``: every quad has its own 4 vertices and ``v/vt/vn`` corners (as
        exporters write per-face normals); ``invert``: inside-out; ``skip``: quads left out."""
        corners = box_corners(lo, hi)
        quads = [q[::-1] if invert else q for i, q in enumerate(BOX_QUADS) if i not in skip]
        if not split:
            first = self.vertices(corners, rgb=rgb)
            for q in quads:
                self.lines.append("f " + " ".join(str(first + c) for c in q))
            return self
        for q in quads:
            first = self.vertices(corners[list(q)], rgb=rgb)
            self.lines += ["vt 0 0", "vt 1 0", "vt 1 1", "vt 0 1", "vn 0 0 1"]
            self.lines.append("f " + " ".join(f"{first + k}/{k + 1}/1" for k in range(4)))
        return self

    def tube(self, radius, z0, z1, segments, *, center=(0.0, 0.0)) -> ObjText:
        """An open cylinder wall (no caps): ``2 * segments`` boundary edges, outward quads."""
        angles = 2 * np.pi * np.arange(segments) / segments
        ring = np.stack([center[0] + radius * np.cos(angles), center[1] + radius * np.sin(angles)])
        low = np.column_stack([ring.T, np.full(segments, z0)])
        high = np.column_stack([ring.T, np.full(segments, z1)])
        first = self.vertices(np.concatenate([low, high]))
        for k in range(segments):
            a, b = first + k, first + (k + 1) % segments
            self.lines.append(f"f {a} {b} {b + segments} {a + segments}")
        return self

    def text(self, newline: str = "\n", trailing: str = "") -> str:
        return newline.join(line + trailing for line in self.lines) + newline


def write(tmp_path, name: str, obj: ObjText | str, **text_kwargs) -> str:
    """Write the OBJ text to ``tmp_path / name`` (UTF-8) and return the path as a string."""
    path = tmp_path / name
    text = obj if isinstance(obj, str) else obj.text(**text_kwargs)
    path.write_bytes(text.encode("utf-8"))
    return str(path)


def signed_volume(mesh) -> float:
    """Signed volume by the divergence theorem (independent of trimesh's mass properties)."""
    t = np.asarray(mesh.triangles)
    return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6)

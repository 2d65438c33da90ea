"""Convex decomposition of object meshes for the simulator, cached on disk and in memory.

Bullet collides a dynamic mesh body as the convex hull of its vertices, so a concave object (a mug, a torus,
most ``random_urdfs`` blobs) needs a set of convex pieces. :func:`convex_pieces` returns them, using pybullet's
built-in V-HACD (``pybullet.vhacd``) for concave meshes and the mesh's own hull for (nearly) convex ones.

Decompositions are cached by a SHA-256 of the mesh (vertices and faces) and the V-HACD settings:
    memory: a per-process LRU of :class:`ConvexPieces` (shared by every physics world of the process);
    disk:   ``<cache_dir>/<key>.obj``, one ``o piece_<i>`` group per convex piece, written atomically, with the
            sha256 of its body in the first line: a file that fails the check (or has none) is recomputed.
The disk file is also what the simulator loads (pybullet turns an OBJ with several groups into a compound of
convex hulls), so a cached object costs one small file read per body.

All vertex arrays are in the object (mesh) frame, metres.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import tempfile
from collections import OrderedDict
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import trimesh

from dataset_gen.sim.quiet import quiet_fds

log = logging.getLogger(__name__)

__all__ = [
    "DecompositionConfig",
    "DecompositionError",
    "ConvexPieces",
    "CacheStats",
    "convex_pieces",
    "mesh_key",
    "cache_stats",
    "clear_memory_cache",
    "default_cache_dir",
    "read_pieces_obj",
    "write_pieces_obj",
    "snap_outside_vertices",
]


class DecompositionError(ValueError):
    """A mesh could not be decomposed (names the object/mesh and the reason)."""


@dataclass(frozen=True)
class DecompositionConfig:
    """How meshes are split into convex pieces.

    Attributes:
        convex_threshold: A mesh whose volume is at least this fraction of its convex hull's volume is
            treated as convex (one piece, its hull); below it V-HACD runs.
        resolution: V-HACD voxel count (10,000 .. 16,000,000); ~0.5 s per random_urdfs object at 100,000.
        max_vertices_per_hull: V-HACD limit on vertices per piece (fewer = faster collision checks).
        concavity: V-HACD maximum concavity.
        min_volume_per_hull: V-HACD adaptive-sampling threshold.
        snap_to_surface: Move piece vertices that V-HACD put outside the mesh onto its surface
            (:func:`snap_outside_vertices`).
        cache_dir: Folder of the disk cache (None: ``$GRASPQ_CACHE_DIR/vhacd`` or ``~/.cache/graspq/vhacd``).
        memory_cache_size: Decompositions kept in memory per process (LRU).
    """

    convex_threshold: float = 0.95
    resolution: int = 100_000
    max_vertices_per_hull: int = 32
    concavity: float = 0.0025
    min_volume_per_hull: float = 0.0001
    snap_to_surface: bool = True
    cache_dir: str | None = None
    memory_cache_size: int = 256

    def __post_init__(self) -> None:
        if not 0.0 < self.convex_threshold <= 1.0:
            raise DecompositionError(f"decomposition.convex_threshold: expected in (0, 1], got {self.convex_threshold}")
        if not 10_000 <= self.resolution <= 16_000_000:
            raise DecompositionError(
                f"decomposition.resolution: expected 10000..16000000 voxels, got {self.resolution}"
            )
        if not 4 <= self.max_vertices_per_hull <= 1024:
            raise DecompositionError(
                f"decomposition.max_vertices_per_hull: expected 4..1024, got {self.max_vertices_per_hull}"
            )
        if self.memory_cache_size < 0:
            raise DecompositionError(f"decomposition.memory_cache_size: expected >= 0, got {self.memory_cache_size}")

    def vhacd_params(self) -> dict:
        """Keyword arguments for ``pybullet.vhacd``."""
        return {
            "resolution": int(self.resolution),
            "maxNumVerticesPerCH": int(self.max_vertices_per_hull),
            "concavity": float(self.concavity),
            "minVolumePerCH": float(self.min_volume_per_hull),
        }


@dataclass(frozen=True, eq=False)
class ConvexPieces:
    """The convex pieces of one mesh.

    Attributes:
        key: Cache key (hex SHA-256 of the mesh and settings).
        pieces: Tuple of (k_i, 3) float64 hull vertex arrays, object frame, m.
        path: OBJ file of the pieces (one ``o`` group each), or None for a single convex piece.
        convex: True if the mesh was treated as convex (one piece, no V-HACD).
        source: Where the pieces came from this time: "computed", "disk" or "memory".
    """

    key: str
    pieces: tuple[np.ndarray, ...]
    path: str | None
    convex: bool
    source: str

    @property
    def vertices(self) -> np.ndarray:
        """(K, 3) all piece vertices stacked, object frame, m."""
        return np.concatenate(self.pieces, axis=0)


@dataclass
class CacheStats:
    """Counters of the decomposition cache in this process."""

    memory_hits: int = 0
    disk_hits: int = 0
    computed: int = 0
    convex: int = 0


_MEMORY: OrderedDict[str, ConvexPieces] = OrderedDict()
_STATS = CacheStats()
_FALLBACK: list[tempfile.TemporaryDirectory] = []


def _fallback_dir() -> Path:
    """A temporary folder for this process's decompositions when the cache folder is not writable."""
    if not _FALLBACK:
        _FALLBACK.append(tempfile.TemporaryDirectory(prefix="graspq_vhacd_"))
    return Path(_FALLBACK[0].name)


def cache_stats() -> CacheStats:
    """A copy of this process's cache counters."""
    return CacheStats(**asdict(_STATS))


def clear_memory_cache() -> None:
    """Forget every in-memory decomposition (the disk cache stays)."""
    _MEMORY.clear()


def default_cache_dir() -> Path:
    """``$GRASPQ_CACHE_DIR/vhacd`` if set, else ``~/.cache/graspq/vhacd``."""
    root = os.environ.get("GRASPQ_CACHE_DIR")
    return (Path(root) if root else Path.home() / ".cache" / "graspq") / "vhacd"


def mesh_key(mesh: trimesh.Trimesh, cfg: DecompositionConfig) -> str:
    """Hex SHA-256 of the mesh's vertices (float64) and faces (int64) and the decomposition settings."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    settings = {"convex_threshold": cfg.convex_threshold, "snap": cfg.snap_to_surface, **cfg.vhacd_params(),
                "format": 1}
    h.update(json.dumps(settings, sort_keys=True).encode())
    return h.hexdigest()


def write_pieces_obj(pieces: tuple[np.ndarray, ...], path: Path) -> None:
    """Write convex pieces as one OBJ (``o piece_<i>`` groups of hull triangles), atomically."""
    lines = []
    offset = 1
    for i, verts in enumerate(pieces):
        hull = trimesh.convex.convex_hull(verts)
        lines.append(f"o piece_{i}")
        lines.extend(f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in np.asarray(hull.vertices))
        lines.extend(f"f {a + offset} {b + offset} {c + offset}" for a, b, c in np.asarray(hull.faces))
        offset += len(hull.vertices)
    path.parent.mkdir(parents=True, exist_ok=True)
    body = "\n".join(lines) + "\n"
    header = f"{_HEADER} sha256={hashlib.sha256(body.encode()).hexdigest()}\n"
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        f.write(header + body)
    os.replace(tmp, path)


_HEADER = "# graspq convex decomposition"


def _checksum_ok(path: Path) -> bool:
    """Whether a cache file carries the sha256 header :func:`write_pieces_obj` writes and its body matches it."""
    data = path.read_bytes()
    first, _, body = data.partition(b"\n")
    prefix = f"{_HEADER} sha256=".encode()
    return first.startswith(prefix) and first[len(prefix):].decode(errors="replace") == hashlib.sha256(body).hexdigest()


def read_pieces_obj(path: str | Path) -> tuple[np.ndarray, ...]:
    """Read the pieces of an OBJ with one ``o``/``g`` group per convex piece (V-HACD output or ours).

    Returns:
        Tuple of (k_i, 3) float64 vertex arrays (the vertices each group's faces use).

    Raises:
        DecompositionError: The file has no faces or a face index out of range.
    """
    path = Path(path)
    vertices: list[list[float]] = []
    groups: list[list[int]] = []
    start_new = True
    for line in path.read_text().splitlines():
        if line.startswith(("o ", "g ")):
            start_new = True
        elif line.startswith("v "):
            vertices.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("f "):
            if start_new:
                groups.append([])
                start_new = False
            groups[-1].extend(int(tok.split("/")[0]) for tok in line.split()[1:])
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    pieces = []
    for idx in groups:
        ids = np.asarray(idx)
        ids = np.where(ids < 0, len(v) + ids, ids - 1)
        if ids.min() < 0 or ids.max() >= len(v):
            raise DecompositionError(f"{path}: face index out of range (file has {len(v)} vertices)")
        pieces.append(v[np.unique(ids)])
    if not pieces:
        raise DecompositionError(f"{path}: no faces, expected one group of faces per convex piece")
    return tuple(pieces)


def _solid_piece(verts: np.ndarray) -> bool:
    if len(verts) < 4:
        return False
    centred = verts - verts.mean(axis=0)
    return bool(np.linalg.matrix_rank(centred, tol=1e-7) == 3)


def snap_outside_vertices(vertices: np.ndarray, mesh: trimesh.Trimesh) -> np.ndarray:
    """Move the vertices that lie outside ``mesh`` onto its surface (closest point); keep the others.

    V-HACD builds its pieces from voxels, so their hulls bulge up to about a voxel (1-2 mm on a 10 cm object at
    100,000 voxels) beyond the surface; snapping takes that bulge out, so the simulated object is not fatter
    than the mesh the sampler and the analytic labels see.

    Args:
        vertices: (k, 3) piece vertices, object frame, m.
        mesh: The watertight object mesh, same frame.

    Returns:
        (k, 3) vertices.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    outside = ~mesh.contains(vertices)
    if not outside.any():
        return vertices
    closest, _, _ = trimesh.proximity.closest_point(mesh, vertices[outside])
    out = vertices.copy()
    out[outside] = closest
    return out


def _run_vhacd(mesh: trimesh.Trimesh, cfg: DecompositionConfig, where: str) -> tuple[np.ndarray, ...]:
    import pybullet

    with tempfile.TemporaryDirectory(prefix="graspq_vhacd_") as tmp:
        src, out, log = (os.path.join(tmp, n) for n in ("in.obj", "out.obj", "log.txt"))
        mesh.export(src, file_type="obj")
        with quiet_fds():
            pybullet.vhacd(src, out, log, **cfg.vhacd_params())
        if not os.path.isfile(out):
            raise DecompositionError(f"{where}: V-HACD wrote no output")
        pieces = read_pieces_obj(out)
    if cfg.snap_to_surface:
        pieces = tuple(snap_outside_vertices(p, mesh) for p in pieces)
    pieces = tuple(p for p in pieces if _solid_piece(p))
    if not pieces:
        raise DecompositionError(f"{where}: V-HACD produced no solid convex piece")
    return pieces


def convex_pieces(mesh: trimesh.Trimesh, cfg: DecompositionConfig | None = None, *, name: str = "mesh") -> ConvexPieces:
    """Convex pieces of ``mesh`` (object frame), from the memory cache, the disk cache or V-HACD.

    Args:
        mesh: Watertight triangle mesh, object frame, m.
        cfg: Decomposition settings (default :class:`DecompositionConfig`).
        name: Used in error messages (e.g. the object id).

    Returns:
        The pieces; ``source`` says which cache level answered.
    """
    cfg = cfg or DecompositionConfig()
    key = mesh_key(mesh, cfg)
    hit = _MEMORY.get(key)
    if hit is not None and hit.path is not None and not os.path.isfile(hit.path):
        del _MEMORY[key]  # the disk file the simulator loads was deleted: rebuild it
        hit = None
    if hit is not None:
        _MEMORY.move_to_end(key)
        _STATS.memory_hits += 1
        return ConvexPieces(hit.key, hit.pieces, hit.path, hit.convex, "memory")
    hull = mesh.convex_hull
    if float(mesh.volume) >= cfg.convex_threshold * float(hull.volume):
        result = ConvexPieces(key, (np.asarray(hull.vertices, dtype=np.float64),), None, True, "computed")
        _STATS.convex += 1
    else:
        cache_dir = Path(cfg.cache_dir).expanduser() if cfg.cache_dir else default_cache_dir()
        path = cache_dir / f"{key[:32]}.obj"
        if path.is_file():
            try:
                if path.read_bytes().partition(b"\n")[0] == _HEADER.encode():  # written before cache checksums
                    log.info("decomposition cache file %s has no checksum (older cache); recomputing it", path)
                    pieces = None
                elif not _checksum_ok(path):
                    raise DecompositionError("checksum mismatch")
                else:
                    pieces = read_pieces_obj(path)
                    source = "disk"
                    _STATS.disk_hits += 1
            except (DecompositionError, ValueError, OSError) as exc:  # corrupt cache entry: recompute
                log.warning("corrupt decomposition cache file %s (%s); recomputing it", path, exc)
                pieces = None
        else:
            pieces = None
        if pieces is None:
            pieces = _run_vhacd(mesh, cfg, name)
            try:
                write_pieces_obj(pieces, path)
            except OSError as exc:  # read-only cache: keep the file in a per-process temporary folder
                path = _fallback_dir() / path.name
                log.warning("decomposition cache %s not writable (%s); using %s", cache_dir, exc, path.parent)
                write_pieces_obj(pieces, path)
            pieces = read_pieces_obj(path)  # the hull vertices exactly as the simulator will load them
            source = "computed"
            _STATS.computed += 1
        result = ConvexPieces(key, pieces, str(path), False, source)
    if cfg.memory_cache_size > 0:
        _MEMORY[key] = result
        while len(_MEMORY) > cfg.memory_cache_size:
            _MEMORY.popitem(last=False)
    return result

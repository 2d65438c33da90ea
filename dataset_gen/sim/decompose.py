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
import math
import os
import tempfile
from collections import OrderedDict
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pybullet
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
    "points_inside",
    "signed_distance",
    "snap_outside_vertices",
    "outside_distance",
    "as_recorded",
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
        max_outside: Fidelity: the pieces' surface may stick out of the mesh by at most this much (m) at the
            ``outside_quantile`` of its area (:func:`outside_distance`); a hull or a V-HACD result that does not
            is replaced by the next V-HACD resolution of ``resolution, *fine_resolutions`` (the best one found is
            kept if none meets it). A hull bridges every concavity (a 95%-volume hull of a 5 cm blob can stand
            15 mm off its dents), and the simulated object must be the one the camera and the analytic labels
            see. None: no fidelity test (the volume criterion and one V-HACD run only).
        outside_quantile: The area quantile ``max_outside`` applies to.
        fine_resolutions: Finer V-HACD voxel counts tried in turn while the pieces miss ``max_outside``.
        cache_dir: Folder of the disk cache (None: ``$GRASPQ_CACHE_DIR/vhacd`` or ``~/.cache/graspq/vhacd``).
        memory_cache_size: Decompositions kept in memory per process (LRU).
    """

    convex_threshold: float = 0.95
    resolution: int = 100_000
    max_vertices_per_hull: int = 32
    concavity: float = 0.0025
    min_volume_per_hull: float = 0.0001
    snap_to_surface: bool = True
    max_outside: float | None = 0.002
    outside_quantile: float = 0.99
    fine_resolutions: tuple[int, ...] = (1_000_000,)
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
        if self.max_outside is not None and not self.max_outside >= 0:
            raise DecompositionError(f"decomposition.max_outside: expected >= 0 m (or null), got {self.max_outside}")
        if not 0.0 < self.outside_quantile <= 1.0:
            raise DecompositionError(f"decomposition.outside_quantile: expected in (0, 1], got {self.outside_quantile}")
        if any(not 10_000 <= r <= 16_000_000 for r in self.fine_resolutions):
            raise DecompositionError(f"decomposition.fine_resolutions: expected voxel counts in 10000..16000000, "
                                     f"got {list(self.fine_resolutions)}")

    def vhacd_params(self, resolution: int | None = None) -> dict:
        """Keyword arguments for ``pybullet.vhacd`` (at ``resolution`` voxels; default ``self.resolution``)."""
        return {
            "resolution": int(self.resolution if resolution is None else resolution),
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


def as_recorded(raw: dict) -> dict:
    """A ``decomposition`` mapping read from a dataset's recorded config: one written before the fidelity test
    (no ``max_outside`` key) was made with the legacy rule, so it reads as ``max_outside: null``."""
    return raw if "max_outside" in raw else {**raw, "max_outside": None}


DECOMPOSITION_FORMAT = 3
"""The version of what :func:`convex_pieces` computes from a mesh and its settings, part of every cache key: 3,
snapping and fidelity by :func:`points_inside` (2: its first directions; 1: trimesh's ``mesh.contains``). The dataset
job records it and refuses to resume a dataset begun at another (its physics labels would mix two shapes)."""


def resumed_format(recorded: int | None, simulated: bool, where: str, kind: str) -> int | None:
    """The :data:`DECOMPOSITION_FORMAT` a resumed output (a dataset, an on-policy folder) keeps on record.

    Today's when nothing in it was simulated yet (``simulated`` false); else ``recorded``, which must be today's: a
    DecompositionError says why not (the caller adds what to do). ``None`` recorded (made before outputs recorded
    it) is kept, with a warning naming ``where``; ``kind`` says what such outputs are ("datasets")."""
    if not simulated:
        return DECOMPOSITION_FORMAT
    if recorded is None:
        log.warning("%s was begun before %s recorded their convex decompositions' format: what is simulated from now "
                    "on uses format %d, what was before may not", where, kind, DECOMPOSITION_FORMAT)
    elif recorded != DECOMPOSITION_FORMAT:
        raise DecompositionError(f"its physics was simulated on convex decompositions of format {recorded}, and this "
                                 f"code makes format {DECOMPOSITION_FORMAT} (docs/dataset.md)")
    return recorded


def mesh_key(mesh: trimesh.Trimesh, cfg: DecompositionConfig) -> str:
    """Hex SHA-256 of the mesh's vertices (float64) and faces (int64) and the decomposition settings."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    settings = {"convex_threshold": cfg.convex_threshold, "snap": cfg.snap_to_surface, **cfg.vhacd_params(),
                "format": DECOMPOSITION_FORMAT}
    if cfg.max_outside is not None:  # (absent for the legacy settings: they have no fidelity test)
        settings.update(max_outside=cfg.max_outside, quantile=cfg.outside_quantile, fine=list(cfg.fine_resolutions))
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


RAY_DIRECTIONS = np.array([[0.4395064455, 0.617598629942, 0.652231566745],  # trimesh's default direction
                           [0.63115459, 0.74522459, 0.21513762],  # two more, random-looking (drawn once, seed
                           [-0.38451234, -0.63949848, -0.66572664]])  # 20261224): no lattice or axis alignment
RAY_DIRECTIONS /= np.linalg.norm(RAY_DIRECTIONS, axis=1, keepdims=True)
"""The fixed ray directions of :func:`points_inside`, tried in turn for the points the previous one left undecided."""


def points_inside(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Which points lie inside a closed mesh: the parity test of ``trimesh``'s ``mesh.contains``, made deterministic.

    A ray is cast both ways along a direction; a point is inside when both rays cross the surface an odd number of
    times, outside when both cross it an even number of times or one crosses nothing. A point whose two rays
    disagree (a ray grazing an edge, a stray face) is tested again along the next of :data:`RAY_DIRECTIONS`;
    one still undecided after the last counts as outside. ``mesh.contains`` retries those points along a direction
    drawn from trimesh's shared, unseeded generator, so its answer (and every decomposition snapped with it)
    could differ from one call to the next.

    Args:
        mesh: Triangle mesh, m.
        points: (n, 3) points, same frame.

    Returns:
        (n,) bool.

    Raises:
        ValueError: ``points`` is not an (n, 3) array.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points_inside: expected (n, 3) points, got shape {points.shape}")
    inside = np.zeros(len(points), dtype=bool)
    todo = np.flatnonzero(trimesh.bounds.contains(mesh.bounds, points))
    for direction in RAY_DIRECTIONS:
        if not todo.size:
            break
        n = len(todo)
        _, ray, _ = mesh.ray.intersects_location(np.vstack((points[todo], points[todo])),
                                                 np.vstack((np.tile(direction, (n, 1)), np.tile(-direction, (n, 1)))),
                                                 multiple_hits=True)
        hits = np.bincount(ray, minlength=2 * n).reshape(2, n)
        odd = hits % 2 == 1
        agree = odd[0] == odd[1]
        inside[todo] = agree & odd[0]
        todo = todo[~agree & (hits > 0).all(axis=0)]
    return inside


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
    outside = ~points_inside(mesh, vertices)
    if not outside.any():
        return vertices
    closest, _, _ = trimesh.proximity.closest_point(mesh, vertices[outside])
    out = vertices.copy()
    out[outside] = closest
    return out


def outside_distance(pieces: tuple[np.ndarray, ...], mesh: trimesh.Trimesh, quantile: float = 0.99,
                     count: int = 4000) -> float:
    """How far convex pieces stick out of a mesh: the ``quantile`` of the distance outside it over their surface.

    ``count`` points are drawn area-uniformly (fixed seed: the answer is deterministic) on the surface of the
    pieces' hulls; points inside the mesh count as 0.

    Args:
        pieces: (k_i, 3) vertex arrays of the convex pieces, object frame, m.
        mesh: The watertight mesh, same frame.
        quantile: Area quantile in (0, 1].
        count: Sample points.

    Returns:
        Distance, m (0: the pieces lie inside the mesh).
    """
    hulls = trimesh.util.concatenate([trimesh.convex.convex_hull(p) for p in pieces])
    pts = trimesh.sample.sample_surface(hulls, count, seed=0)[0]
    out = np.maximum(-signed_distance(mesh, pts), 0.0)  # positive inside
    return float(np.quantile(out, quantile))


def signed_distance(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """``trimesh.proximity.signed_distance`` with :func:`points_inside` for the sign: the same values, no random draw.

    Distance to the closest surface point, positive inside (and within ``trimesh.tol.merge`` of the surface),
    negative outside. The sign comes from the closest face's normal where the point projects into that face, else
    from the ray parity test (trimesh's order, so the ray tests stay few).

    Args:
        mesh: Watertight triangle mesh, m.
        points: (n, 3) points, same frame.

    Returns:
        (n,) m.
    """
    points = np.asarray(points, dtype=np.float64)
    closest, distance, face = trimesh.proximity.closest_point(mesh, points)
    off = np.flatnonzero(distance > trimesh.tol.merge)
    if not off.size:
        return distance
    normals = mesh.face_normals[face[off]]
    rel = points[off] - closest[off]
    projection = points[off] - normals * np.einsum("ij,ij->i", rel, normals)[:, None]
    bary = trimesh.triangles.points_to_barycentric(mesh.triangles[face[off]], projection)
    on_face = ~((bary < -trimesh.tol.merge) | (bary > 1 + trimesh.tol.merge)).any(axis=1)
    sign = np.sign(np.einsum("ij,ij->i", normals[on_face], points[off[on_face]] - projection[on_face]))
    distance[off[on_face]] *= -sign
    inside = points_inside(mesh, points[off[~on_face]])
    distance[off[~on_face]] *= np.where(inside, 1.0, -1.0)
    return distance


def _run_vhacd(mesh: trimesh.Trimesh, cfg: DecompositionConfig, where: str, resolution: int | None = None
               ) -> tuple[np.ndarray, ...]:
    with tempfile.TemporaryDirectory(prefix="graspq_vhacd_") as tmp:
        src, out, log = (os.path.join(tmp, n) for n in ("in.obj", "out.obj", "log.txt"))
        mesh.export(src, file_type="obj")
        with quiet_fds():
            pybullet.vhacd(src, out, log, **cfg.vhacd_params(resolution))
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
    hull_piece = (np.asarray(hull.vertices, dtype=np.float64),)
    hull_off = math.inf  # how far the hull stands out of the mesh (inf: it fails the volume rule)
    if float(mesh.volume) >= cfg.convex_threshold * float(hull.volume):
        hull_off = 0.0 if cfg.max_outside is None else outside_distance(hull_piece, mesh, cfg.outside_quantile)
    result = None
    if hull_off > (0.0 if cfg.max_outside is None else cfg.max_outside):
        cache_dir = Path(cfg.cache_dir).expanduser() if cfg.cache_dir else default_cache_dir()
        path = cache_dir / f"{key[:32]}.obj"
        pieces, source = _read_cached(path), "disk"
        if pieces is not None:
            _STATS.disk_hits += 1
        else:
            pieces, source = _decompose(mesh, cfg, name, hull_piece, hull_off), "computed"
            if pieces is not hull_piece:  # (the bridging hull may still be the most faithful shape)
                path = _write_cached(pieces, path, cache_dir)
                pieces = read_pieces_obj(path)  # the hull vertices exactly as the simulator will load them
                _STATS.computed += 1
        if pieces is not hull_piece:
            result = ConvexPieces(key, pieces, str(path), False, source)
    if result is None:
        result = ConvexPieces(key, hull_piece, None, True, "computed")
        _STATS.convex += 1
    if cfg.memory_cache_size > 0:
        _MEMORY[key] = result
        while len(_MEMORY) > cfg.memory_cache_size:
            _MEMORY.popitem(last=False)
    return result


def _read_cached(path: Path) -> tuple[np.ndarray, ...] | None:
    """The pieces of a disk cache file, or None when there is none, it predates checksums or it is corrupt."""
    if not path.is_file():
        return None
    try:
        if path.read_bytes().partition(b"\n")[0] == _HEADER.encode():  # written before cache checksums
            log.info("decomposition cache file %s has no checksum (older cache); recomputing it", path)
            return None
        if not _checksum_ok(path):
            raise DecompositionError("checksum mismatch")
        return read_pieces_obj(path)
    except (DecompositionError, ValueError, OSError) as exc:  # corrupt cache entry: recompute
        log.warning("corrupt decomposition cache file %s (%s); recomputing it", path, exc)
        return None


def _write_cached(pieces: tuple[np.ndarray, ...], path: Path, cache_dir: Path) -> Path:
    """Write the pieces to ``path``, or to a per-process temporary folder when the cache is read-only."""
    try:
        write_pieces_obj(pieces, path)
    except OSError as exc:
        path = _fallback_dir() / path.name
        log.warning("decomposition cache %s not writable (%s); using %s", cache_dir, exc, path.parent)
        write_pieces_obj(pieces, path)
    return path


def _decompose(mesh: trimesh.Trimesh, cfg: DecompositionConfig, where: str, hull_piece: tuple[np.ndarray, ...],
               hull_off: float) -> tuple[np.ndarray, ...]:
    """V-HACD at ``cfg.resolution``, then at each of ``cfg.fine_resolutions`` while the pieces stick out of the
    mesh by more than ``cfg.max_outside``; the first faithful result, else the most faithful one (``hull_piece``,
    ``hull_off`` m out, included)."""
    if cfg.max_outside is None:
        return _run_vhacd(mesh, cfg, where)
    best, best_off = hull_piece, hull_off
    for res in (cfg.resolution, *cfg.fine_resolutions):
        pieces = _run_vhacd(mesh, cfg, where, res)
        off = outside_distance(pieces, mesh, cfg.outside_quantile)
        if off < best_off:
            best, best_off = pieces, off
        if off <= cfg.max_outside:
            return pieces
    log.info("%s: no decomposition within %.1f mm of the mesh; the best stands %.1f mm out (%g area quantile)",
             where, 1000 * cfg.max_outside, 1000 * best_off, cfg.outside_quantile)
    return best

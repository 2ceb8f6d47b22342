"""Statistical shape analysis of faces in dense correspondence.

References
----------
Gower, J. C. (1975). Generalized Procrustes analysis. Psychometrika 40, 33–51.
https://doi.org/10.1007/BF02291478
Cootes, T. F. et al. (1995). Active shape models. CVIU 61(1), 38–59.
https://doi.org/10.1006/cviu.1995.1004
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..align import umeyama
from ..errors import InputError


def _check_shapes(shapes) -> np.ndarray:
    s = np.asarray(shapes, dtype=np.float64)
    if s.ndim != 3 or s.shape[2] != 3:
        raise InputError(f"`shapes` should have shape (N, V, 3), shape is {s.shape}")
    if s.shape[0] < 2:
        raise InputError("`shapes` needs at least two faces")
    if not np.isfinite(s).all():
        raise InputError("`shapes` contains NaN or infinite values")
    return s


def check_variance(variance: float, *, name: str = "`variance`") -> float:
    """Check a fraction of variance to keep: a finite number in (0, 1].

    Parameters
    ----------
    variance : float
    name : str
        How the message names the value (``"--variance"`` on the command line).

    Returns
    -------
    float

    Raises
    ------
    InputError
        Not a number, not finite, or outside (0, 1].
    """
    try:
        v = float(variance)
    except (TypeError, ValueError):
        raise InputError(f"{name} should be a fraction in (0, 1], got {variance!r}") from None
    if not (np.isfinite(v) and 0 < v <= 1):
        raise InputError(f"{name} should be a fraction in (0, 1] (e.g. 0.98), got {variance!r}")
    return v


def similarity_to(source: np.ndarray, target: np.ndarray, *, scale: bool = True,
                  weights: np.ndarray | None = None) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity (Umeyama 1991) mapping ``source`` onto ``target``.

    Parameters
    ----------
    source, target : (V, 3) float64
    scale : bool
        Estimate a uniform scale (else 1).
    weights : (V,) float64, optional

    Returns
    -------
    s : float
    R : (3, 3) float64
        Proper rotation.
    t : (3,) float64
        ``target ≈ s * source @ R.T + t``.

    References
    ----------
    Umeyama, S. (1991). Least-squares estimation of transformation parameters between two
    point patterns. IEEE TPAMI 13(4), 376–380. https://doi.org/10.1109/34.88573
    """
    t = umeyama(np.asarray(source, float), np.asarray(target, float), scale=scale, weights=weights)
    return float(t.scale), t.rotation, t.translation


def _region_weights(region, n_vertices: int) -> np.ndarray | None:
    """(V,) float64 0/1 weights from a (V,) bool region (None: every vertex counts alike)."""
    if region is None:
        return None
    r = np.asarray(region)
    if r.dtype != bool or r.shape != (n_vertices,):
        raise InputError(f"`region` should be a ({n_vertices},) bool array, got {r.dtype} {r.shape}")
    if r.sum() < 3:
        raise InputError(f"`region` should select at least 3 vertices, it selects {int(r.sum())}")
    return r.astype(np.float64)


def procrustes_align(shapes, *, scale: bool = True, iterations: int = 20, tol: float = 1e-8,
                     region: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Generalised Procrustes analysis of corresponding shapes.

    Parameters
    ----------
    shapes : (N, V, 3) float64, mm
    scale : bool
        Remove size as well as position and orientation.
    iterations : int
    tol : float
        Stop when the mean changes by less than this (RMS over the region, mm).
    region : (V,) bool, optional
        The vertices that the alignment, the centring and the size are computed from (default:
        all). Every vertex is carried along by each shape's similarity.

    Returns
    -------
    aligned : (N, V, 3) float64
    mean : (V, 3) float64
        The consensus, centred on the region's centroid and scaled to the mean centroid size
        (over the region) of the input.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> base = rng.normal(size=(10, 3))
    >>> c, s = np.cos(0.3), np.sin(0.3)
    >>> rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    >>> aligned, mean = procrustes_align(np.stack([base, 2 * base @ rot.T + 5]))
    >>> bool(np.allclose(aligned[0], aligned[1]))
    True
    """
    s = _check_shapes(shapes)
    w = _region_weights(region, s.shape[1])
    sel = slice(None) if w is None else w > 0
    size = np.sqrt(((s[:, sel] - s[:, sel].mean(1, keepdims=True)) ** 2).sum((1, 2))).mean()
    mean = s[0] - s[0][sel].mean(0)
    aligned = s.copy()
    for _ in range(iterations):
        for i in range(len(s)):
            sc, r, t = similarity_to(s[i], mean, scale=scale, weights=w)
            aligned[i] = sc * s[i] @ r.T + t
        new = aligned.mean(0)
        new -= new[sel].mean(0)
        if scale:
            new *= size / np.sqrt((new[sel] ** 2).sum())
        change = np.sqrt(((new[sel] - mean[sel]) ** 2).sum(1).mean())
        mean = new
        if change < tol:
            break
    return aligned, mean


#: RMS deviation from the mean (mm) below which aligned faces count as one shape
_SAME_SHAPE_MM = 1e-6


@dataclass(frozen=True, eq=False)
class ShapeModel:
    """A linear (PCA) shape model of faces in correspondence.

    Attributes
    ----------
    mean : (V, 3) float64, mm
    modes : (K, V, 3) float64
        Orthonormal principal directions (as stacked vectors).
    stdev : (K,) float64, mm
        Standard deviation of the training shapes along each mode.
    explained : (K,) float64
        Fraction of total variance per mode.
    faces : (F, 3) int64 or None
    scale : bool
        Whether size was removed before the analysis.
    region : (V,) bool or None
        The vertices the model was fitted on (None: all). Outside it the modes are zero: the
        model's faces keep the mean there.
    scores : (N, K) float64, mm, or None
        PC scores of the training shapes: each aligned shape's deviation from the mean
        projected on each mode (divide by ``stdev`` for standard deviations).
    variances : (M,) float64, mm², or None
        Variance along every principal component of the training set (``M = min(N, 3V)``,
        the last ones zero), kept modes and the rest: the scree plot's values.
    aligned : (N, V, 3) float64, mm, or None
        The training shapes after generalised Procrustes alignment (same order as given).
    """

    mean: np.ndarray
    modes: np.ndarray
    stdev: np.ndarray
    explained: np.ndarray
    faces: np.ndarray | None = None
    scale: bool = True
    region: np.ndarray | None = None
    scores: np.ndarray | None = None
    variances: np.ndarray | None = None
    aligned: np.ndarray | None = None

    def project(self, vertices: np.ndarray, *, align: bool = True) -> np.ndarray:
        """Mode coefficients (in standard deviations) of a shape, (K,); aligned to the mean over the region."""
        v = np.asarray(vertices, dtype=np.float64)
        if v.shape != self.mean.shape:
            raise InputError(f"`vertices` should have shape {self.mean.shape}, shape is {v.shape}")
        if align:
            w = None if self.region is None else np.asarray(self.region, dtype=np.float64)
            sc, r, t = similarity_to(v, self.mean, scale=self.scale, weights=w)
            v = sc * v @ r.T + t
        d = (v - self.mean).ravel()
        return (self.modes.reshape(len(self.modes), -1) @ d) / np.maximum(self.stdev, 1e-12)

    def reconstruct(self, coefficients: np.ndarray) -> np.ndarray:
        """Shape from coefficients in standard deviations, (V, 3) mm."""
        c = np.asarray(coefficients, dtype=np.float64)
        k = len(c)
        if k > len(self.modes):
            raise InputError(f"model has {len(self.modes)} modes, got {k} coefficients")
        return self.mean + np.tensordot(c * self.stdev[:k], self.modes[:k], axes=1)

    def sample(self, n: int, *, rng: np.random.Generator | None = None) -> np.ndarray:
        """Random plausible faces, (n, V, 3) mm, coefficients ~ N(0, 1)."""
        rng = np.random.default_rng() if rng is None else rng
        return np.stack([self.reconstruct(rng.standard_normal(len(self.modes))) for _ in range(n)])


def fit_shape_model(shapes, *, faces: np.ndarray | None = None, variance: float = 0.98,
                    n_modes: int | None = None, scale: bool = True, region: np.ndarray | None = None) -> ShapeModel:
    """Procrustes-align faces in correspondence and fit a PCA shape model.

    Parameters
    ----------
    shapes : (N, V, 3) float64, mm
        Reconstructed skins (prototype vertex order).
    faces : (F, 3) int64, optional
    variance : float
        Keep the fewest modes explaining this fraction of variance, in (0, 1] (ignored with
        ``n_modes``).
    n_modes : int, optional
    scale : bool
        Remove size before the analysis.
    region : (V,) bool, optional
        Analyse these vertices only (e.g. the face region, or the vertices every scan observed):
        the alignment, the variance and the modes come from them; the other vertices are
        carried along by the alignment into the mean and stay zero in the modes. Default: all.

    Returns
    -------
    ShapeModel

    Raises
    ------
    InputError
        ``variance`` outside (0, 1], ``n_modes`` below 1, bad ``shapes`` or ``region``, or faces
        that are all the same shape once aligned (no variation to model).
    """
    variance = check_variance(variance)
    if n_modes is not None and (isinstance(n_modes, bool) or not isinstance(n_modes, (int, np.integer))
                                or n_modes < 1):
        raise InputError(f"`n_modes` should be a positive integer, got {n_modes!r}")
    aligned, mean = procrustes_align(shapes, scale=scale, region=region)
    sel = np.ones(aligned.shape[1], dtype=bool) if region is None else np.asarray(region, dtype=bool)
    x = (aligned - mean)[:, sel].reshape(len(aligned), -1)
    if not np.sqrt((x**2).mean()) > _SAME_SHAPE_MM:
        raise InputError(f"the {len(aligned)} faces have the same shape once aligned; a shape model needs "
                         "at least two different faces")
    u, sv, vt_sel = np.linalg.svd(x, full_matrices=False)
    vt = np.zeros((len(vt_sel), aligned.shape[1], 3))
    vt[:, sel] = vt_sel.reshape(len(vt_sel), -1, 3)
    var = sv**2 / max(len(aligned) - 1, 1)
    total = var.sum()
    expl = var / total if total > 0 else np.zeros_like(var)
    if n_modes is None:
        n_modes = int(np.searchsorted(np.cumsum(expl), variance) + 1)
    n_modes = max(1, min(n_modes, len(sv)))
    return ShapeModel(mean, vt[:n_modes], np.sqrt(var[:n_modes]), expl[:n_modes], faces, scale,
                      None if region is None else sel.copy(), scores=u[:, :n_modes] * sv[:n_modes],
                      variances=var, aligned=aligned)


def mirror_correspondence(vertices: np.ndarray, *, axis: int = 0) -> np.ndarray:
    """Index of each vertex's mirror partner across the plane ``x = 0`` (nearest neighbour).

    Parameters
    ----------
    vertices : (V, 3) float64
        A symmetric template (the prototype skin).

    Returns
    -------
    (V,) int64
    """
    m = np.array(vertices, dtype=np.float64)
    m[:, axis] *= -1
    return cKDTree(vertices).query(m, workers=-1)[1].astype(np.int64)


def asymmetry(vertices: np.ndarray, mirror: np.ndarray, *, axis: int = 0,
              region: np.ndarray | None = None) -> np.ndarray:
    """Per-vertex asymmetry (mm): distance between a vertex and its mirrored partner,
    after aligning the mirrored face onto the original (so pose does not count).

    Parameters
    ----------
    vertices : (V, 3) float64
    mirror : (V,) int64
        From :func:`mirror_correspondence` on the prototype.
    axis : int
        The axis the prototype is mirrored along (x).
    region : (V,) bool, optional
        Align the mirrored face on these vertices (and their partners) only, e.g. the face
        without the interpolated back of the head (default: all).

    Returns
    -------
    (V,) float64
    """
    v = np.asarray(vertices, dtype=np.float64)
    m = v[mirror].copy()
    m[:, axis] *= -1
    w = _region_weights(region, len(v))
    if w is not None:
        w = w * w[np.asarray(mirror)]
    s, r, t = similarity_to(m, v, scale=False, weights=w)
    return np.linalg.norm(v - (m @ r.T + t), axis=1)

"""SIFT keypoints, correspondences across neighbouring views, single-view suppression and feature types.

The paper's §VI.B: SIFT features of the training views; the same *physical feature* seen in several views is
one chain of correspondences between neighbouring views; features seen in a single view are suppressed; similar
descriptors are grouped into *feature types* by clustering one mean descriptor per physical feature (average
linkage; clustering every raw descriptor would be slow and split physical features).

Correspondences: with a rendered object the surface point of every keypoint is known (back-projection), so two
keypoints of neighbouring views correspond when their surface points are within a tolerance, their scales agree
and they are mutual nearest neighbours by descriptor among such candidates. With photographs (a turntable),
mutual nearest neighbours passing Lowe's ratio test in both directions, then RANSAC on the fundamental matrix
(the object's rigid rotation between the views) and the same scale check.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.cluster.hierarchy import fcluster, linkage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

DESCRIPTOR_SIZE = 128
SCALE_RATIO = 1.5  # corresponding keypoints of neighbouring views differ in size by at most this factor


@dataclass(frozen=True)
class Keypoints:
    """One image's SIFT keypoints: xy (N, 2) pixels, size (N,) diameter in pixels, angle (N,) degrees,
    response (N,), octave (N,) and descriptors (N, 128) float32 (OpenCV's, integer-valued 0..255)."""

    xy: np.ndarray
    size: np.ndarray
    angle: np.ndarray
    response: np.ndarray
    octave: np.ndarray
    descriptors: np.ndarray

    def __len__(self) -> int:
        return len(self.size)


def make_sift(features) -> cv2.SIFT:
    """`cv2.SIFT.create` (`cv2.SIFT_create`) with the settings of `settings.Features`."""
    return cv2.SIFT.create(
        0, features.n_octave_layers, features.contrast_threshold, features.edge_threshold, features.sigma
    )


def detect(image: np.ndarray, sift: cv2.SIFT) -> Keypoints:
    """SIFT keypoints and descriptors of a grey uint8 image, sorted by (row, column, size, angle) so that the
    order does not depend on OpenCV's threading."""
    kps, desc = sift.detectAndCompute(image, None)
    if not kps:
        return Keypoints(
            np.zeros((0, 2)),
            np.zeros(0),
            np.zeros(0),
            np.zeros(0),
            np.zeros(0, np.int32),
            np.zeros((0, DESCRIPTOR_SIZE), np.float32),
        )
    xy = np.array([k.pt for k in kps], dtype=float)
    size = np.array([k.size for k in kps], dtype=float)
    angle = np.array([k.angle for k in kps], dtype=float)
    order = np.lexsort((angle, size, xy[:, 0], xy[:, 1]))
    return Keypoints(
        xy[order],
        size[order],
        angle[order],
        np.array([k.response for k in kps])[order],
        np.array([k.octave for k in kps], dtype=np.int32)[order],
        desc[order].astype(np.float32),
    )


def mutual_best(i: np.ndarray, j: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The candidate pairs (i, j) with distance d that are each other's nearest: per i the smallest d, per j
    the smallest d, kept where both agree (ties broken by index)."""
    if len(i) == 0:
        return i, j
    o = np.lexsort((j, d, i))
    first_i = o[np.r_[True, i[o][1:] != i[o][:-1]]]
    o = np.lexsort((i, d, j))
    first_j = o[np.r_[True, j[o][1:] != j[o][:-1]]]
    both = np.intersect1d(first_i, first_j)
    return i[both], j[both]


def match_by_surface(
    surf_a: np.ndarray,
    surf_b: np.ndarray,
    kp_a: Keypoints,
    kp_b: Keypoints,
    tolerance: float,
    max_descriptor_distance: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Correspondences (ia, ib) between two views of a rendered object.

    surf_a (Na, 3), surf_b (Nb, 3): object-frame surface points of the keypoints (NaN: not on the object).
    Candidates: surface points within `tolerance` (m), sizes within `SCALE_RATIO`, descriptor distance at most
    `max_descriptor_distance`; kept: mutual nearest neighbours by descriptor among the candidates.
    """
    ok_a = np.flatnonzero(np.isfinite(surf_a).all(1))
    ok_b = np.flatnonzero(np.isfinite(surf_b).all(1))
    if len(ok_a) == 0 or len(ok_b) == 0:
        return np.zeros(0, int), np.zeros(0, int)
    pairs = cKDTree(surf_b[ok_b]).query_ball_point(surf_a[ok_a], tolerance)
    ia = np.repeat(ok_a, [len(p) for p in pairs])
    ib = ok_b[np.concatenate([np.asarray(p, dtype=int) for p in pairs])] if len(ia) else np.zeros(0, int)
    ratio = kp_a.size[ia] / kp_b.size[ib]
    d = np.linalg.norm(kp_a.descriptors[ia] - kp_b.descriptors[ib], axis=1)
    keep = (ratio <= SCALE_RATIO) & (ratio >= 1 / SCALE_RATIO) & (d <= max_descriptor_distance)
    return mutual_best(ia[keep], ib[keep], d[keep])


def match_turntable(
    kp_a: Keypoints, kp_b: Keypoints, ratio: float, ransac_px: float, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Correspondences (ia, ib) between two photographs of a turntable: mutual nearest neighbours (exact L2)
    passing the ratio test both ways, sizes within `SCALE_RATIO`, then the inliers of a RANSAC fundamental
    matrix (`ransac_px` pixels; OpenCV's RNG seeded with `seed`) that also move like their 6 nearest
    neighbours (within `ransac_px` or 20 % of their median displacement: a surface moves smoothly, and a
    match sliding along its epipolar line does not). Fewer than 8 candidates cannot be checked
    and give no correspondences. Keypoints whose appearance does not move with the object — on the
    silhouette, or on patterns symmetric about the turntable's axis such as a lid's rings — pass the check
    too (nothing in two photographs tells them apart); they become physical features that carry little."""
    if len(kp_a) < 2 or len(kp_b) < 2:
        return np.zeros(0, int), np.zeros(0, int)
    bf = cv2.BFMatcher(cv2.NORM_L2)
    fwd = bf.knnMatch(kp_a.descriptors, kp_b.descriptors, k=2)
    bwd = bf.knnMatch(kp_b.descriptors, kp_a.descriptors, k=2)
    back = {m[0].queryIdx: m[0].trainIdx for m in bwd if len(m) == 2 and m[0].distance < ratio * m[1].distance}
    pairs = [
        (m[0].queryIdx, m[0].trainIdx)
        for m in fwd
        if len(m) == 2 and m[0].distance < ratio * m[1].distance and back.get(m[0].trainIdx) == m[0].queryIdx
    ]
    if len(pairs) < 8:
        return np.zeros(0, int), np.zeros(0, int)
    ia, ib = np.array(pairs).T
    r = kp_a.size[ia] / kp_b.size[ib]
    keep = (r <= SCALE_RATIO) & (r >= 1 / SCALE_RATIO)
    ia, ib = ia[keep], ib[keep]
    if len(ia) < 8:
        return np.zeros(0, int), np.zeros(0, int)
    cv2.setRNGSeed(seed)
    _, mask = cv2.findFundamentalMat(kp_a.xy[ia], kp_b.xy[ib], cv2.FM_RANSAC, ransac_px, 0.999, 5000)
    if mask is None:
        return np.zeros(0, int), np.zeros(0, int)
    inl = mask.ravel().astype(bool)
    ia, ib = ia[inl], ib[inl]
    keep = _moves_with_neighbours(kp_a.xy[ia], kp_b.xy[ib], ransac_px)
    order = np.argsort(ia[keep], kind="stable")
    return ia[keep][order], ib[keep][order]


def _moves_with_neighbours(xa: np.ndarray, xb: np.ndarray, tolerance_px: float, k: int = 6) -> np.ndarray:
    """(n,) bool: the match's displacement xb − xa is within `tolerance_px` (or 20 %) of the median
    displacement of its k nearest other matches in the first image (a surface moves smoothly)."""
    n = len(xa)
    if n <= k:
        return np.ones(n, dtype=bool)
    disp = xb - xa
    _, nn = cKDTree(xa).query(xa, k + 1)
    med = np.median(disp[nn[:, 1:]], axis=1)
    dev = np.linalg.norm(disp - med, axis=1)
    return dev <= np.maximum(tolerance_px, 0.2 * np.linalg.norm(med, axis=1))


def chain_features(offsets: np.ndarray, edges: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Physical feature id (M,) of every keypoint: connected components of the correspondence graph.

    offsets (V + 1,): the keypoints of view v are the global indices offsets[v]..offsets[v+1]; edges: global
    (ia, ib) pairs. Ids are numbered in the order of each feature's first keypoint.
    """
    n = int(offsets[-1])
    if edges:
        ia = np.concatenate([e[0] for e in edges]).astype(int)
        ib = np.concatenate([e[1] for e in edges]).astype(int)
    else:
        ia = ib = np.zeros(0, int)
    graph = coo_matrix((np.ones(len(ia)), (ia, ib)), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    return _canonical(labels)


def _canonical(labels: np.ndarray) -> np.ndarray:
    """Relabel 0..K-1 in the order of first appearance."""
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    return rank[inverse.ravel()]


def single_view_mask(feature: np.ndarray, view: np.ndarray) -> np.ndarray:
    """(M,) bool: True for the keypoints of physical features seen in only one view (to be suppressed).

    feature (M,), view (M,): each keypoint's physical feature and view. A feature with two keypoints in the
    same view and none elsewhere is still single-view.
    """
    pairs = np.unique(np.stack([feature, view], 1), axis=0)
    n_views = np.bincount(pairs[:, 0], minlength=int(feature.max()) + 1 if len(feature) else 0)
    return n_views[feature] < 2


def feature_types(mean_descriptors: np.ndarray, distance: float) -> np.ndarray:
    """Feature type (P,) of each physical feature: average-linkage clusters of the mean descriptors (P, 128)
    cut at Euclidean `distance`, numbered in the order of each type's first feature."""
    p = len(mean_descriptors)
    if p < 2:
        return np.zeros(p, dtype=np.int64)
    tree = linkage(np.asarray(mean_descriptors, dtype=float), method="average", metric="euclidean")
    return _canonical(fcluster(tree, t=distance, criterion="distance"))


def group_mean(values: np.ndarray, group: np.ndarray, n_groups: int) -> np.ndarray:
    """(G, ...) mean of `values` (M, ...) per group id (M,) in 0..G-1."""
    flat = values.reshape(len(values), -1).astype(float)
    sums = np.zeros((n_groups, flat.shape[1]))
    np.add.at(sums, group, flat)
    counts = np.bincount(group, minlength=n_groups)
    return (sums / np.maximum(counts, 1)[:, None]).reshape((n_groups, *values.shape[1:]))

"""Sub-pixel centres of blobs: redness weights, and the lens-distortion correction.

Weights: the default is a redness-weighted centroid (``blob.centroid = "weighted"``),
chosen by measurement on the sim's frames (anti-aliased squares, bilinear lens remap,
blur, noise; ``picker bench fiducials``, 200 frames, seeds 0 and 1, no distortion
correction): 0.078 px RMS against ground truth, against 0.12 px for plain moments of the
binary mask; within 150 px of the
image centre 0.04 px against 0.10 px. The weight is linear in how much of a pixel the tape
covers, so edge pixels count for what they cover instead of all or nothing. On a real
camera with gamma that linearity is only approximate; ``"binary"`` is kept as the
alternative.

Distortion: a distorted square's pixel centroid is not the image of its centre (up to
~0.7 px in the sim camera's corners, r > 250 px). :func:`undistort_centroids` moves each
centroid to the image of the centroid of the *undistorted* blob, from the blob's pixel
moments and the camera model: the same figures go from 0.108 px RMS in the image's outer
fifth to 0.036 px, 0.705 px worst to 0.13 px (seed 0, 200 frames).
"""

from __future__ import annotations

import cv2
import numpy as np

from picker.camera import CameraModel

__all__ = ["undistort_centroids", "weighted_moments"]

# Newton from the pinhole guess: at most 3 steps (the sim camera's border needs 3 for
# 1e-9 px), stopping once every residual is below the tolerance.
_NEWTON_STEPS = 3
_NEWTON_TOL_PX = 1e-6
# (dx, dy) in steps: the centre, the four axis neighbours, the four diagonals.
_STENCIL = np.array(
    [[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1], [1, 1], [-1, -1], [1, -1], [-1, 1]], float
)


def weighted_moments(
    patch_bgr: np.ndarray, lab: np.ndarray, i: int, pad: int
) -> dict[str, float] | None:
    """Moments of the blob and a ``pad`` px ring, weighted by background-subtracted redness.

    Redness R - G is a linear function of the pixel colour, so under linear mixing (the
    anti-aliased edge, lens resampling, blur) a pixel's redness is linear in the fraction
    of it the tape covers; normalised between the background level (the ring's mean) and
    the tape level (the mask's mean) it is that coverage. Pixels of other blobs are left
    out.

    Args:
        patch_bgr: h x w x 3 uint8 around the blob.
        lab: h x w int32 component labels of the same patch (0 = background).
        i: the blob's label.
        pad: ring width [px] (``blob.pad_px``).

    Returns:
        ``cv2.moments`` of the weights (patch coordinates), or None if the contrast is too
        small to normalise (the caller falls back to the binary mask's moments).

    Example:
        >>> patch = np.full((14, 14, 3), 200, np.uint8)
        >>> patch[2:12, 3:13] = (25, 20, 200)
        >>> lab = (patch[..., 1] == 20).astype(np.int32)
        >>> m = weighted_moments(patch, lab, 1, 2)
        >>> m["m10"] / m["m00"], m["m01"] / m["m00"]
        (7.5, 6.5)
    """
    red = cv2.subtract(patch_bgr[..., 2], patch_bgr[..., 1], dtype=cv2.CV_32F)
    own = (lab == i).view(np.uint8)
    # Only pixels within pad px of the mask: the box's far corners (for a turned square) are
    # wood whose grain, clipped at 0, would add weight unevenly.
    ring = (lab == 0).view(np.uint8)
    ring = cv2.dilate(own, np.ones((2 * pad + 1,) * 2, np.uint8)) & ring if pad > 0 else ring & 0
    # Means, not medians: 3x cheaper, and the few edge pixels in the mask only lower the
    # tape level, which grows the weight by the same factor all round (no shift).
    fg = cv2.mean(red, own)[0]
    bg = cv2.mean(red, ring)[0] if ring.any() else 0.0
    if fg - bg < 20.0:
        return None
    w = cv2.max(cv2.min((red - np.float32(bg)) * np.float32(1.0 / (fg - bg)), 1.0), 0.0)
    w *= own | ring  # other blobs' pixels weigh nothing
    return cv2.moments(w)


def undistort_centroids(
    centroid_px: np.ndarray, cov_px2: np.ndarray, camera: CameraModel
) -> np.ndarray:
    """Pixel centroids of distorted blobs -> images of the undistorted blobs' centroids.

    The lens maps the normalized plane to pixels by ``d`` (:meth:`CameraModel.distort`).
    A blob whose weights on the normalized plane have centroid ``c`` and covariance
    ``Sx`` shows up in the image with pixel centroid ``u0 = E[d(x) D(x)] / E[D(x)]``,
    where ``D = det J`` is the pixel area of a unit of normalized area. To second order
    about ``c``::

        u0 = d(c) + 1/2 sum_jk H_jk Sx_jk + S grad_u(log D)
        Sx = J^-1 S J^-T,   grad_x(log D)_k = trace(J^-1 dJ/dx_k),   grad_u = J^-T grad_x

    with ``J``, ``H`` the first and second derivatives of ``d`` and ``S`` the blob's pixel
    covariance; so the image of the centre is ``d(c) = u0 - (the two terms)``. Third-order
    terms vanish for a centrally symmetric blob; against the definition (every pixel
    mapped through ``normalize``, weighted by its area there) it agrees to 0.004 px for a
    30 px square at r = 300 px, 0.03 px for a 50 px one (the fourth-order terms). The
    area term matters as much as the curvature term: without it the outer fifth's RMS on
    the sim's frames goes from 0.108 to 0.076 px only, not to 0.036 px.

    The derivatives are central differences of ``d`` over a 1 px stencil about
    ``x0 = normalize(u0)``, found by Newton's method from the pinhole guess on the same
    stencil (2-3 steps, to below 1e-6 px): what :meth:`CameraModel.normalize` gives, but since the
    stencil is needed anyway, 0.20 ms for 15 blobs against 0.34 ms for ``normalize``
    followed by the stencil (one core). Never the blob's pixels or the image.

    Args:
        centroid_px: N x 2 pixel centroids (distorted pixels).
        cov_px2: N x 2 x 2 weighted pixel covariances ``mu_pq / m00`` [px^2].
        camera: the camera that took the image (intrinsics and distortion).

    Returns:
        N x 2 pixels. A row keeps its pixel centroid where the expansion does not hold:
        the blob (to 3 sigma) reaches past the distortion's fold, where the model stops
        being one-to-one (only the extreme corners of the sim camera), or Newton did not
        converge (no preimage).

    Example:
        >>> from picker.camera import sim_camera
        >>> S = np.diag([200.0, 200.0])[None]  # a ~50 px square
        >>> undistort_centroids(np.array([[100.0, 80.0]]), S, sim_camera()).round(2)
        array([[99.56, 79.71]])
    """
    u0 = np.asarray(centroid_px, float).reshape(-1, 2)
    S = np.asarray(cov_px2, float).reshape(-1, 2, 2)
    n = len(u0)
    if n == 0 or not np.any(camera.dist):
        return u0.copy()
    h = 1.0 / camera.fx  # ~1 px: second differences accurate to ~1e-6 of the curvature
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        x, d, r, J = _preimage(u0, camera, h)
        out, Sx = _second_order(u0, S, d, J, h)
        # The blob's extent on the normalized plane: 3 sigma along its major axis.
        reach = np.hypot(x[:, 0], x[:, 1]) + 3.0 * np.sqrt(np.linalg.eigvalsh(Sx)[:, 1])
        ok = (
            (np.hypot(r[:, 0], r[:, 1]) < 1e-3)
            & (reach < camera.fold_radius)
            & np.isfinite(out).all(axis=1)
        )
    out[~ok] = u0[~ok]
    return out


_Jacobian = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _preimage(
    u0: np.ndarray, camera: CameraModel, h: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, _Jacobian]:
    """Newton's method for ``x0 = normalize(u0)`` on the stencil of step ``h``.

    Returns:
        x0 (N x 2), ``d`` on the stencil about it (N x 9 x 2), the residual ``d(x0) - u0``
        (N x 2) and the Jacobian ``J = [[a, b], [c, e]]`` as (a, b, c, e, det J).
    """
    stencil = h * _STENCIL[None]
    y = (u0[:, 1] - camera.cy) / camera.fy
    x = np.stack([(u0[:, 0] - camera.cx - camera.skew * y) / camera.fx, y], axis=-1)
    for step in range(_NEWTON_STEPS + 1):
        d = camera.distort(x[:, None, :] + stencil)
        r = d[:, 0] - u0
        a = (d[:, 1, 0] - d[:, 2, 0]) / (2 * h)  # J = [[a, b], [c, e]]
        b = (d[:, 3, 0] - d[:, 4, 0]) / (2 * h)
        c = (d[:, 1, 1] - d[:, 2, 1]) / (2 * h)
        e = (d[:, 3, 1] - d[:, 4, 1]) / (2 * h)
        det = a * e - b * c
        if step == _NEWTON_STEPS or not np.abs(r).max() > _NEWTON_TOL_PX:
            break
        x = x - np.stack([e * r[:, 0] - b * r[:, 1], a * r[:, 1] - c * r[:, 0]], -1) / det[:, None]
    return x, d, r, (a, b, c, e, det)


def _second_order(
    u0: np.ndarray, S: np.ndarray, d: np.ndarray, J: _Jacobian, h: float
) -> tuple[np.ndarray, np.ndarray]:
    """``u0`` less the curvature and area terms (see :func:`undistort_centroids`), and the
    blobs' normalized-plane covariances ``Sx`` (N x 2 x 2)."""
    a, b, c, e, det = J
    n = len(u0)
    d0 = d[:, 0]
    Hxx = (d[:, 1] - 2 * d0 + d[:, 2]) / h**2  # n x 2: d2 u / dx2
    Hyy = (d[:, 3] - 2 * d0 + d[:, 4]) / h**2
    Hxy = (d[:, 5] + d[:, 6] - d[:, 7] - d[:, 8]) / (4 * h * h)
    Ji = np.stack([e, -b, -c, a], axis=-1).reshape(n, 2, 2) / det[:, None, None]
    # trace(J^-1 M) for M = dJ/dx (columns Hxx, Hxy) and dJ/dy (columns Hxy, Hyy)
    gx = (e * Hxx[:, 0] - b * Hxx[:, 1] - c * Hxy[:, 0] + a * Hxy[:, 1]) / det
    gy = (e * Hxy[:, 0] - b * Hxy[:, 1] - c * Hyy[:, 0] + a * Hyy[:, 1]) / det
    Sx = Ji @ S @ Ji.transpose(0, 2, 1)
    curvature = 0.5 * (Hxx * Sx[:, :1, 0] + 2 * Hxy * Sx[:, :1, 1] + Hyy * Sx[:, 1:, 1])
    grad_u = np.einsum("nki,nk->ni", Ji, np.stack([gx, gy], axis=-1))  # J^-T grad_x
    return u0 - curvature - np.einsum("nij,nj->ni", S, grad_u), Sx

"""Figures shared by the label chain and the evaluation: camera projection and the
attention-on-RGB overlay (paper Fig. 5), drawn with matplotlib (headless: Agg)."""
from __future__ import annotations

import io

import matplotlib.pyplot as plt  # headless: matplotlib picks Agg; notebooks keep their backend
import numpy as np


def figure_png(fig, dpi: int = 100) -> bytes:
    """PNG bytes of a matplotlib figure, which is then closed."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return buf.getvalue()


def project_points(points, intrinsics, extrinsic) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole projection of world points (N,3) into the image: camera = inv(extrinsic)
    (extrinsic is camera-to-base, OpenCV axes), pixel = K p / z. Returns ``uv (N,2)`` and
    ``in_front (N,)`` (z > 0)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    k = np.asarray(intrinsics, dtype=np.float64)
    e = np.asarray(extrinsic, dtype=np.float64)
    if k.shape != (3, 3) or e.shape != (4, 4):
        raise ValueError(f"attention example: fields 'intrinsics'/'extrinsic': expected (3,3)/(4,4), got {k.shape}/{e.shape}")
    cam = (np.linalg.inv(e) @ np.c_[p, np.ones(len(p))].T).T[:, :3]
    front = cam[:, 2] > 1e-9
    z = np.where(front, cam[:, 2], 1.0)
    uv = (k @ (cam / z[:, None]).T).T[:, :2]
    return uv, front


def plot_attention_overlay(rgb, intrinsics, extrinsic, camera_points, weights, object_position,
                           centroid=None, peak=None, title: str | None = None):
    """Paper Fig. 5: attention before touch on one rollout frame. The camera points are
    projected onto the RGB frame and drawn as a heat overlay coloured (and sized) by their
    attention weight; the object (geometric centre, independent of the head), the
    highest-weight point and the centroid are marked; the title gives peak/centroid errors."""
    img = np.asarray(rgb)
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    pts = np.asarray(camera_points, dtype=np.float64).reshape(-1, 3)
    if w.shape[0] != pts.shape[0]:
        raise ValueError(f"attention example: field 'weights': expected ({pts.shape[0]},), got {w.shape}")
    obj = np.asarray(object_position, dtype=np.float64).reshape(3)
    peak = pts[int(np.argmax(w))] if peak is None else np.asarray(peak, dtype=np.float64).reshape(3)
    centroid = (w[:, None] * pts).sum(0) / max(w.sum(), 1e-12) if centroid is None else np.asarray(centroid, dtype=np.float64).reshape(3)
    fig, ax = plt.subplots(figsize=(5.0, 5.0 * img.shape[0] / max(img.shape[1], 1)), layout="constrained")
    ax.imshow(img)
    uv, front = project_points(pts, intrinsics, extrinsic)
    order = np.argsort(w[front])
    wn = w[front][order] / max(float(w.max()), 1e-12)
    sc = ax.scatter(uv[front][order, 0], uv[front][order, 1], c=w[front][order], cmap="inferno",
                    s=4 + 60 * wn, alpha=0.35 + 0.6 * wn)
    fig.colorbar(sc, ax=ax, fraction=0.046, pad=0.02, label="attention weight")
    for pos, marker, color, lab in ((obj, "+", "cyan", "object"), (peak, "x", "lime", "peak"),
                                    (centroid, "o", "white", "centroid")):
        (uv1,), (f,) = project_points(pos[None], intrinsics, extrinsic)
        if f:
            ax.scatter([uv1[0]], [uv1[1]], marker=marker, s=80, color=color if marker != "o" else "none",
                       edgecolors=color if marker == "o" else None, linewidths=1.5, label=lab)
    ax.set_xlim(0, img.shape[1])
    ax.set_ylim(img.shape[0], 0)
    ax.axis("off")
    ax.legend(fontsize=7, loc="lower right")
    err = f"peak {1000 * np.linalg.norm(peak - obj):.0f} mm / centroid {1000 * np.linalg.norm(centroid - obj):.0f} mm"
    ax.set_title(f"{title + ': ' if title else ''}{err}", fontsize=9)
    return fig

"""How much a derived clip looks like its target style: the ``style_score`` of its index row.

The classifier is the benchmark's (bench/quality.py): ``engine.descriptor.style_features``
(per-joint rotation-vector means and spreads, radians, and cadence, steps/s) of a clip,
content-centred, and the nearest centroid of the z-scored features
(``engine.descriptor.Centroids``). It is trained on what the catalog holds: its captured clips
of one skeleton with a ``style:`` tag and a ``content:`` tag. A clip's content group is its
``content:`` and ``take:`` tags; each clip is centred by the mean features of its group, and
only groups of two clips or more train (a clip alone in its group centres to nothing).

A B' is placed relative to its B: its features minus B's, plus the centroid of B's style
(B' = B is at B's centroid; for B the neutral take of its group, this is the benchmark's own
centring, which subtracts that take). With d the distance in the classifier's z-scored space
(training spreads), c_B the centroid of B's style and c_T the target's::

    style_score = (1 + (d(B', c_B) - d(B', c_T)) / d(c_B, c_T)) / 2

dimensionless, in [0, 1] (triangle inequality): 0 at B's style's centroid, 1 at the target's,
above 0.5 when B' is nearer the target's centroid than B's. Change of definition: bump
``STYLE_SCORE_VERSION``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow.compute as pc

from engine import quat
from engine.descriptor import Centroids, style_features
from engine.kinematics import local_rotations
from engine.motion import Motion, travelling_root
from engine.represent import mean_rotations

from .errors import CatalogError
from .schema import STYLE_SCORE_VERSION
from .store import Catalog

__all__ = ["STYLE_SCORE_VERSION", "StyleModel", "StyleScorer", "build", "fit", "reference_of", "tag_value", "train"]


def tag_value(tags: list[str] | tuple[str, ...], key: str) -> str | None:
    """The value of the first ``key:`` tag, or None."""
    return next((t.partition(":")[2] for t in tags if t.partition(":")[0] == key), None)


@dataclass(frozen=True)
class StyleModel:
    """The style classifier of one skeleton, as trained on a catalog's captures.

    Attributes
    ----------
    joints : (j,) int, the joints measured (below the travelling root)
    reference : (j, 4) quaternions, each joint's mean rotation over the training clips
    centroids : the classifier, on content-centred features
    features : clip id → its (uncentred) features (j * 6 + 1,), for every training clip
    """

    joints: np.ndarray
    reference: np.ndarray
    centroids: Centroids
    features: dict[str, np.ndarray]

    def of(self, m: Motion) -> np.ndarray:
        """A clip's features (j * 6 + 1,): radians, then steps/s."""
        return style_features(m, self.reference, self.joints)

    def score(self, f_new: np.ndarray, f_b: np.ndarray, style_b: str | None, target: str | None) -> float | None:
        """The style score (module docstring) of a clip with features ``f_new`` made from B
        (features ``f_b``, style ``style_b``) towards the style ``target``; None when either
        style is not one the classifier knows, or they are the same."""
        labels = self.centroids.labels
        if style_b not in labels or target not in labels or style_b == target:
            return None
        i, j = labels.index(style_b), labels.index(target)
        c = self.centroids
        d = c.distances(np.asarray(f_new) - np.asarray(f_b) + c.centres[i] * c.scale)
        span = float(np.linalg.norm(c.centres[i] - c.centres[j]))
        return float(0.5 * (1.0 + (d[i] - d[j]) / max(span, 1e-12)))


def fit(features: np.ndarray, styles: list[str], groups: list[str]) -> Centroids | None:
    """The classifier from features (n, d), their styles (n) and content groups (n): each clip
    centred by its group's mean; groups of one clip left out. None when fewer than two styles
    remain."""
    x = np.asarray(features, dtype=np.float64)
    g = np.asarray(groups, dtype=object)
    names, which, counts = np.unique(g.astype(str), return_inverse=True, return_counts=True)
    means = np.zeros((len(names), x.shape[1]))
    np.add.at(means, which, x)
    means /= counts[:, None]
    keep = counts[which] >= 2
    ys = [s for s, k in zip(styles, keep, strict=True) if k]
    if len(set(ys)) < 2:
        return None
    return Centroids.fit((x - means[which])[keep], ys)


def reference_of(motions: list[Motion]) -> tuple[np.ndarray, np.ndarray]:
    """The joints below the travelling root (j,) and the mean of their mean local rotations
    over the clips (j, 4): what every clip's rotations are taken relative to."""
    m0 = motions[0]
    root = travelling_root(m0.skeleton, [m0])
    joints = np.arange(root + 1, m0.skeleton.n_joints)
    means = np.stack([mean_rotations(local_rotations(m)[:, joints]) for m in motions])
    return joints, quat.mean(means)


def train(catalog: Catalog, skeleton_id: str) -> StyleModel | None:
    """The style classifier of the catalog's captures of one skeleton with ``style:`` and
    ``content:`` tags (read once: memory holds them all while it is trained); None when they
    make no classifier (fewer than two styles in groups of two)."""
    t = catalog.table()
    t = t.filter(pc.and_(pc.equal(t.column("kind"), "captured"), pc.equal(t.column("skeleton_id"), skeleton_id)))
    rows = [r for r in t.select(["clip_id", "tags"]).to_pylist()
            if tag_value(r["tags"], "style") and tag_value(r["tags"], "content")]  # fmt: skip
    ids, motions, kept = [], [], []
    for r, m in zip(rows, catalog.read_motions([r["clip_id"] for r in rows]), strict=True):
        if isinstance(m, Motion):  # a clip that cannot be read trains nothing (fsck says why)
            ids.append(r["clip_id"])
            motions.append(m)
            kept.append(r)
    styles = [tag_value(r["tags"], "style") or "" for r in kept]
    groups = [f"{tag_value(r['tags'], 'content')}/{tag_value(r['tags'], 'take') or ''}" for r in kept]
    return build(motions, styles, groups, ids)


def build(motions: list[Motion], styles: list[str], groups: list[str], ids: list[str]) -> StyleModel | None:
    """The style classifier of captures of one skeleton (``train``, or the benchmark's files):
    their styles, content groups and ids; None when they make none."""
    if not motions:
        return None
    joints, ref = reference_of(motions)
    x = np.stack([style_features(m, ref, joints) for m in motions])
    centroids = fit(x, styles, groups)
    if centroids is None:
        return None
    return StyleModel(joints, ref, centroids, dict(zip(ids, x, strict=True)))


class StyleScorer:
    """The style scores of one run's B': a classifier per skeleton, trained on first use and
    kept (``catalog.enrich.Plan`` holds one, so that it is trained once per run)."""

    def __init__(self) -> None:
        self._models: dict[str, StyleModel | None] = {}

    def model(self, catalog: Catalog, skeleton_id: str) -> StyleModel | None:
        if skeleton_id not in self._models:
            self._models[skeleton_id] = train(catalog, skeleton_id)
        return self._models[skeleton_id]

    def score(
        self, catalog: Catalog, b_prime: Motion, b_id: str, skeleton_id: str, b_tags: list[str], set_tags: list[str]
    ) -> float | None:
        """B''s style score towards the recipe's ``style:`` tag from B's (module docstring):
        None when the recipe sets no style, B has none, or the catalog lacks captures of either."""
        target, style_b = tag_value(set_tags, "style"), tag_value(b_tags, "style")
        if target is None or style_b is None:
            return None
        model = self.model(catalog, skeleton_id)
        if model is None or style_b not in model.centroids.labels or target not in model.centroids.labels:
            return None
        f_b = model.features.get(b_id)
        if f_b is None:  # B is not a training capture (a derived clip, or of no content)
            try:
                f_b = model.of(catalog.read_motion(b_id))
            except CatalogError:
                return None
        return model.score(model.of(b_prime), f_b, style_b, target)

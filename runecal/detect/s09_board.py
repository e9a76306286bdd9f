"""Detector stage ``board``: the board's other tags where the decoded ones predict them.

On a multi-tag board, once a tag is decoded the board layout predicts where every other tag lies
(``TagParams.board_guided``): each missing tag is looked for at its predicted place, starting
from the homography of the nearest decoded tag (associated at ``guide_tol``, refitted), and
accepted by stage ``decode_verify``'s geometric checks
(:meth:`runecal.detect.s08_decode_verify.TagVerifier.finish`), without a ring search or decoding.
This finds tags that cannot be decoded on their own (cut by the image border, tiny or heavily
foreshortened). :class:`BoardCompleter` is the ``complete`` callback of
:func:`runecal.detect.s07_rings.find_rings`, called after every accepted tag.
"""

from __future__ import annotations

import numpy as np

from .conics import fit_homography
from .s08_decode_verify import TagVerifier

__all__ = ["BoardCompleter"]


class BoardCompleter:
    """Stage ``board`` for one image, on the dots and checks of ``verifier``.

    Parameters
    ----------
    verifier : TagVerifier
        The image's stage ``decode_verify`` (its target, dots, camera, parameters, the dots
        already taken and the rejection counts, which the guided tags share).
    """

    def __init__(self, verifier: TagVerifier):
        self.verifier = verifier
        self._tried: set = set()  # (missing tag, guide tag) pairs already tried

    def __call__(self, found: list) -> list:
        """Tags of the board not in ``found``, looked for where the decoded ones predict them.

        See ``TagParams.board_guided``. Each missing tag is tried once per guide (the nearest
        decoded tag on the board; remembered across calls); new detections also guide,
        nearest first.

        Returns
        -------
        list of TagDetection
            The new detections (``guided = True``), in the order found.
        """
        from types import SimpleNamespace

        v = self.verifier
        p = v.params
        tg = v.target
        if not p.board_guided or len(tg.tags) < 2 or not found:
            return []
        have = {d.tag_index for d in found}
        guides = list(found)
        centres = np.array([t.center for t in tg.tags], float)
        Kinv = np.linalg.inv(v.camera.K)
        new = []
        progress = True
        while progress:
            progress = False
            missing = [i for i in range(len(tg.tags)) if i not in have and tg.tags[i].family in v.fams]
            if not missing:
                break
            gidx = np.array([d.tag_index for d in guides])
            # the closest (missing tag, guide) pair on the board first
            dist = np.linalg.norm(centres[missing][:, None] - centres[gidx][None], axis=2)
            for flat in np.argsort(dist, axis=None, kind="stable"):
                mi, gi = np.unravel_index(flat, dist.shape)
                ti, g = missing[mi], guides[gi]
                if ti in have or (ti, g.tag_index) in self._tried:
                    continue
                self._tried.add((ti, g.tag_index))
                tag = tg.tags[ti]
                Hb = Kinv @ g.homography
                Hb = Hb / Hb[2, 2]
                sel = np.flatnonzero(tg.dot_tag == ti)
                xy_b = tg.dot_xyz[sel, :2]
                img, _ = v.associate(Hb, xy_b, tg.dot_radius[sel], tol=p.guide_tol)
                ok = img >= 0
                if ok.sum() < max(p.min_dots, 6):
                    v.reject("guided: too few dots near the prediction")
                    continue
                H2 = fit_homography(xy_b[ok], v.planes.x0[img[ok]])
                if H2 is None:
                    continue
                fam = v.fams[tag.family]
                dec = SimpleNamespace(id=int(tag.id), original_id=int(fam.original_id(int(tag.id))),
                                      rotation=0, errors=0, erasures=0, margin=0)
                # seed: H2 was fitted to exactly these dots, so an unchanged association in
                # finish needs no second refit
                det = v.finish(tag.family, H2, ti, dec, seed=np.where(ok, img, -1), guided=True)
                if det:
                    new.append(det)
                    guides.append(det)
                    have.add(ti)
                    progress = True
                    break  # new guide: recompute the nearest pairs
        return new

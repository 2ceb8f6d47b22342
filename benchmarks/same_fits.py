"""Four small reconstructions written to JSON, to check that a refactoring leaves the fits unchanged.

The fits (a scaled, noisy copy of the prototype skin as the scan): with landmarks and the layers; without
landmarks (the two-fit refit); from a template; with the identity prior and landmark symmetry. The output
holds the fitted vertices, the landmarks, the stage names, the layers' names and the report less its seconds.
Run it on two versions of the code and compare the files::

    git archive e52bad7 src | tar -x -C /tmp/old
    PYTHONPATH=/tmp/old/src python benchmarks/same_fits.py /tmp/before.json
    PYTHONPATH=src python benchmarks/same_fits.py /tmp/after.json
    cmp /tmp/before.json /tmp/after.json && echo identical
"""

from __future__ import annotations

import json
import sys

import numpy as np


def _strip(d):
    if isinstance(d, dict):
        return {a: _strip(b) for a, b in d.items() if a != "seconds"}
    return d


def main(out: str) -> None:
    from anatoface.pipeline import reconstruct  # the name both versions have
    from anatoface.prototype import load_prototype
    try:  # the flat parameter class, by the name each version gives it
        from anatoface.params import FlatParams as FitParams
    except ImportError:
        from anatoface.skin.fit import FitParams

    p = load_prototype()
    skin = p.skin
    rng = np.random.default_rng(1)
    subj = skin.vertices * 1.05 + rng.normal(0, 0.2, skin.vertices.shape)
    faces = skin.faces[np.all(skin.face_region[skin.faces], axis=1)]
    lm = {n: subj[i] + rng.normal(0, 1.0, 3) for n, i in p.landmarks.items()}
    cases = {
        "landmarks": dict(landmarks=lm, params=FitParams(max_iterations=6), adapt_layers=True),
        "no_landmarks": dict(landmarks=None, params=FitParams(levels="coarse", max_iterations=4), adapt_layers=False),
        "template": dict(landmarks=lm, params=FitParams(max_iterations=4, landmark_warp=False), adapt_layers=False,
                         template=subj + 0.5),
        "identity": dict(landmarks=lm, params=FitParams(max_iterations=3, identity_modes=10, landmark_symmetry=0.5),
                         adapt_layers=False),
    }
    rows = {}
    for name, kw in cases.items():
        if hasattr(kw["params"], "grouped"):  # the stage classes' version takes them grouped
            kw["params"] = kw["params"].grouped()
        r = reconstruct((subj, faces), kw.pop("landmarks"), **kw)
        rows[name] = {"vertices": r.vertices.tolist(), "report": _strip(r.report), "stages": list(r.stages),
                      "layers": sorted(r.layers), "landmarks": np.asarray(r.landmarks_scan).tolist()}
    with open(out, "w") as fh:
        json.dump(rows, fh, default=float)


if __name__ == "__main__":
    main(sys.argv[1])

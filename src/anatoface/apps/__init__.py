"""Applications of the consistent parameterisation.

Every reconstructed head shares the prototype's topology, so vertex ``i`` means the same
anatomical point on every face. That makes these one-liners on arrays:

- :mod:`~anatoface.apps.stats`: generalised Procrustes analysis and a PCA shape model,
  asymmetry maps;
- :mod:`~anatoface.apps.morph`: morphing between faces (skin, skull and muscle layers);
- :mod:`~anatoface.apps.texture`: texture transfer from a scan into the prototype's UV atlas;
- :mod:`~anatoface.apps.database`: face-recognition databases with inter-subject (identity)
  and intra-subject (expression, pose) variation;
- :mod:`~anatoface.apps.anthropometry`: Farkas' craniofacial distances and indices, read off
  every model at the same landmark vertices;
- :mod:`~anatoface.apps.capture`: expression capture, the muscle activations that pose a
  subject's neutral model into an expressive reconstruction (replayable on any model).
"""

"""Identification of a person's knee model from recorded trials (``nmes fit``).

``protocols`` (the ``id-*`` scenarios and simulated recordings), ``recordings`` (CSV,
``nmes run`` and ``nmes hw run`` readers), ``model`` (parameters and the batched engine
prediction), ``fit`` (least squares, uncertainty, identifiability), ``report``
(subject.toml, fit.json, figure), ``recovery`` (the recovery study), ``cli``.
See docs/identification.md.
"""

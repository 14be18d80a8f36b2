"""Controllers: pure, discrete-time, batched. See :mod:`nmes.controllers.base`."""

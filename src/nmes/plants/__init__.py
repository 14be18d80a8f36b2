"""Plants: parameters plus a pure, batched derivative. See :mod:`nmes.plants.base`."""

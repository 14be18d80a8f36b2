"""Cohort studies: a scenario over virtual subjects, locally or on a Dask cluster."""

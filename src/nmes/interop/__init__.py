"""Files other tools read and write: OpenSim, BIDS-motion, CSV exports of a run folder
(:mod:`.export`), and lab recordings (CSV, C3D) imported into the recording format
``nmes fit`` reads (:mod:`.recording`, :mod:`.imports`).

The run folder is read once into a :class:`~nmes.interop.runs.RunData` (a simulated
``nmes run`` folder or a ``nmes hw run`` folder with its trial log); every writer takes
that. Angles are degrees in every file written here, time is seconds from the start of
the trial.
"""

"""Live trial view: a page on loopback showing a trial as its log is written.

``logreader`` turns the trial log (triallog.py) into small batches for the page and
needs nothing beyond the standard library; ``server`` (the ``view`` extra: starlette and
uvicorn) serves the page and the batches as server-sent events, in a process of its own;
``launcher`` starts that process from ``nmes hw run --view`` and passes its Stop
requests to the supervisor. The control loop never waits on any of it: the loop writes
its log with ``os.write`` as always, and the view reads the file.
"""

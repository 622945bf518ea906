"""Catalogue surveys: record sets from files and catalogues (``sets``), one Dask task per set
(``task``: the set read and checked as ``quake check`` checks it, one row), the engine that runs them
(``engine``), the motor sizing from the rows (``sizing``), and a whole survey from the parsed
inputs to its rows and document (``run``)."""

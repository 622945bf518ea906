"""Ground motion as a signal: the record (``record``), its processing (``processing``), response
spectra and fidelity measures (``spectra``), what processing removed (``losses``), sample-series
helpers (``series``). NumPy and SciPy only: no robot code and no CasADi, usable without the rest."""

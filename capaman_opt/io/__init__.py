"""The edges: the only code that reads or writes files.

``problem_file`` (TOML problems -> typed objects, errors naming file, line, table and key),
``records`` (strong-motion record readers: PEER AT2, CSMIP V2, CSV), ``export``
(CSV and JSON outputs, written atomically, never a NaN).
"""

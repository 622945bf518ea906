"""Figures (matplotlib, Agg backend): one module per verb family.

Imported only by the verbs that draw, so that start-up stays light.
"""

# savefig's PNG options: zlib level 3 writes files within 10 % of the default level 6's in
# a third less time (the figures are the last thing every verb waits for).
PNG = {"format": "png", "pil_kwargs": {"compress_level": 3}}


def png_bytes(fig: object, dpi: float) -> bytes:
    """A matplotlib Figure drawn to PNG bytes (``PNG`` options)."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, dpi=dpi, **PNG)  # type: ignore[attr-defined]
    return buf.getvalue()


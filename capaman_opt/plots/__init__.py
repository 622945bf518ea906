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


def warm_up() -> None:
    """Draw a small figure with the texts of the package's figures (the default font at sizes 7-11).

    A process that will draw figures from a result it waits for (``commands.prefork``) runs
    this meanwhile: matplotlib's font look-ups (one per font size) and its first-draw set-up
    are then done before the result comes, instead of adding 0.03-0.1 s to its first figure.
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(3, 2))
    ax = fig.subplots()
    ax.plot([0.0, 1.0], [0.0, 1.0], label="crank 1")
    ax.set_title("(a) title", fontsize=10, loc="left")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("alpha (deg)")
    for size in (7, 8, 9, 11):
        fig.text(0.1, 0.1 * size / 7, "0123456789 .,-+()% abc", fontsize=size)
    ax.legend(fontsize=8)
    png_bytes(fig, 30)

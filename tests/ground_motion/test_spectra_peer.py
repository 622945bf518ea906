"""Response spectra against PEER's own: the pSa that PEER's search report lists for every component of the
shared download (``_SearchResults.csv``, section "Unscaled Horizontal & Vertical Spectra, as recorded"),
read here with the csv module, independently of the package's readers of that report."""

from __future__ import annotations

import numpy as np
from testdata import PEER_DOWNLOAD, peer_metadata, peer_section

from capaman_opt.ground_motion.spectra import response_spectrum
from capaman_opt.io.records import read_at2

G = 9.80665  # m/s^2 per g: PEER lists pSa in g
TOL = 0.005  # issue 21: within 0.5 % of PEER's listed pSa


def _peer_spectra() -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """PEER's periods (s) and its pSa (g) by column title ('RSN-1 Horizontal-1 pSa (g)')."""
    rows = peer_section("Unscaled Horizontal & Vertical Spectra")
    head = [h.strip() for h in rows[0]]
    table = {h: np.array([float(r[k]) if r[k].strip() else np.nan for r in rows[1:]]) for k, h in enumerate(head)}
    return table.pop("Period (sec)"), table


def test_spectra_match_peers_listed_psa_on_every_horizontal_ordinate():
    periods, psa = _peer_spectra()
    band = (periods >= 0.05) & (periods <= 5.0)
    checked, worst = 0, (0.0, "")
    for rsn, meta in peer_metadata().items():
        for h in ("Horizontal-1", "Horizontal-2"):
            rec = read_at2(PEER_DOWNLOAD / meta[f"{h} Acc. Filename"])
            ref = psa[f"RSN-{rsn} {h} pSa (g)"][band] * G
            err = np.abs(response_spectrum(rec.accel, rec.dt, periods[band], 0.05) / ref - 1.0)
            k = int(np.argmax(err))
            if err[k] > worst[0]:
                worst = (float(err[k]), f"RSN {rsn} {h} (dt = {rec.dt} s) at T = {periods[band][k]} s")
            checked += ref.size
    assert checked == 12 * band.sum()  # six sets, two horizontals each, every ordinate of the band
    assert worst[0] <= TOL, f"{100 * worst[0]:.3f} % off PEER's pSa: {worst[1]}"

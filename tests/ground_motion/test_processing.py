"""Tests of capaman_opt.processing.

Every reference is analytic or comes from an established library (scipy's ODE solver,
scipy.signal.lsim), never from the code under test.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import signal
from scipy.integrate import solve_ivp

from capaman_opt.errors import InputError
from capaman_opt.ground_motion.processing import (
    Ground,
    ProcessingSettings,
    bandpass,
    baseline_correct,
    cosine_taper,
    demean,
    integrate,
    process,
    resample,
)
from capaman_opt.ground_motion.spectra import compare_displacement, fidelity, response_spectrum
from capaman_opt.quake.similitude import Similitude, scale

G = 9.80665  # m/s^2 per g (standard gravity)


# --------------------------------------------------------------------------- integrate


def _sine_integration_errors(dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Errors of integrate() on a = A sin(w t), v0 = -A/w, against the exact solution."""
    amp, w, t_end = 2.0, 2 * np.pi * 1.3, 5.0
    t = np.arange(0.0, t_end + dt / 2, dt)
    v, d = integrate(amp * np.sin(w * t), dt, v0=-amp / w, d0=0.0)
    # Exact: v = -A/w cos(w t), d = -A/w^2 sin(w t) (with v(0) = -A/w, d(0) = 0).
    return t, v - (-amp / w * np.cos(w * t)), d - (-amp / w**2 * np.sin(w * t))


def test_integrate_sine_matches_analytic_within_trapezoid_error():
    amp, w, t_end = 2.0, 2 * np.pi * 1.3, 5.0
    for dt in (0.01, 0.005):
        t, ev, ed = _sine_integration_errors(dt)
        # Euler-Maclaurin: the composite trapezoid rule over [0, t] errs by
        # dt^2/12 (f'(t) - f'(0)) + O(dt^4). For v (f = a = A sin wt):
        #   e_v = dt^2/12 * A w (cos wt - 1),            |e_v| <= dt^2/12 * 2 A w.
        # d is the trapezoid of v_num = v + e_v; the trapezoid of v errs by
        # dt^2/12 (a(t) - a(0)) and that of e_v is its integral to O(dt^4), so
        #   e_d = dt^2/12 * (2 A sin wt - A w t),        |e_d| <= dt^2/12 * A (2 + w t_end).
        pred_v = dt**2 / 12 * amp * w * (np.cos(w * t) - 1)
        pred_d = dt**2 / 12 * (2 * amp * np.sin(w * t) - amp * w * t)
        bound_v = dt**2 / 12 * 2 * amp * w
        bound_d = dt**2 / 12 * amp * (2 + w * t_end)
        # The O(dt^4) remainder is ~ (w dt)^2 / 60 of the leading term: < 1 % here.
        assert np.max(np.abs(ev)) <= 1.01 * bound_v
        assert np.max(np.abs(ed)) <= 1.01 * bound_d
        assert np.max(np.abs(ev - pred_v)) <= 0.01 * bound_v
        assert np.max(np.abs(ed - pred_d)) <= 0.01 * bound_d


def test_integrate_error_is_second_order():
    _, ev1, ed1 = _sine_integration_errors(0.01)
    _, ev2, ed2 = _sine_integration_errors(0.005)
    for e1, e2 in ((ev1, ev2), (ed1, ed2)):
        ratio = np.max(np.abs(e1)) / np.max(np.abs(e2))
        assert 3.8 < ratio < 4.2, ratio


def test_integrate_constant_acceleration_is_exact():
    # Trapezoid is exact for linear integrands: v = v0 + g t, d = d0 + v0 t + g t^2/2.
    dt, g, v0, d0 = 0.02, -1.5, 0.3, 0.1
    t = dt * np.arange(101)
    v, d = integrate(np.full(t.size, g), dt, v0=v0, d0=d0)
    np.testing.assert_allclose(v, v0 + g * t, rtol=0, atol=1e-13)
    np.testing.assert_allclose(d, d0 + v0 * t + 0.5 * g * t**2, rtol=0, atol=1e-12)


# --------------------------------------------------------------------------- baseline, taper


def test_demean():
    x = np.array([1.0, 2.0, 6.0])
    np.testing.assert_allclose(demean(x), [-2.0, -1.0, 3.0])


def test_baseline_correct_removes_polynomial_drift():
    dt, amp, cycles = 0.01, 0.5, 40
    t = dt * np.arange(4000)  # 40 s
    sine = amp * np.sin(2 * np.pi * 1.0 * t)  # 40 whole cycles: zero mean
    drift = 0.8 - 0.09 * t + 0.004 * t**2  # up to ~2.4 m/s^2, five times the sine
    res = baseline_correct(sine + drift, dt, 2)
    rms = lambda x: float(np.sqrt(np.mean(x**2)))  # noqa: E731
    assert rms(drift) > 4 * rms(sine)
    # The fit also takes the sine's own projection on the quadratics. With x = 2t/T - 1
    # and whole cycles, sin(pi N (x + 1)) is odd, so only the Legendre P1 term is
    # non-zero: c1 = (3/2) int x sin(...) dx = -3 A / (pi N), rms c1 / sqrt(3)
    # = sqrt(3) A / (pi N) (about 2 % of the sine here). The drift itself must be gone.
    expected = math.sqrt(3) * amp / (math.pi * cycles)
    assert rms(res - sine) == pytest.approx(expected, rel=0.02)
    assert rms(res - sine) < 0.03 * rms(sine)


def test_baseline_correct_is_exact_on_a_polynomial_and_order0_demeans():
    dt = 0.05
    t = dt * np.arange(200)
    cubic = 1.0 + 2.0 * t - 0.3 * t**2 + 0.01 * t**3
    assert np.max(np.abs(baseline_correct(cubic, dt, 3))) < 1e-10
    x = np.sin(t) + 3.0
    np.testing.assert_allclose(baseline_correct(x, dt, 0), x - x.mean(), atol=1e-14)


def test_cosine_taper_zero_ends_untouched_middle():
    n, frac = 1001, 0.1
    x = np.linspace(1.0, 2.0, n)
    y = cosine_taper(x, frac)
    assert y[0] == 0.0 and y[-1] == 0.0
    m = int(frac * (n - 1))  # tapered samples on each end
    np.testing.assert_array_equal(y[m + 1 : n - m - 1], x[m + 1 : n - m - 1])
    ramp = y[: m + 1] / x[: m + 1]
    assert np.all(np.diff(ramp) > 0) and np.all((ramp >= 0) & (ramp <= 1))
    np.testing.assert_array_equal(cosine_taper(x, 0.0), x)


# --------------------------------------------------------------------------- bandpass


def _butter_gain_filtfilt(f: float, fc: float, n: int, dt: float, kind: str) -> float:
    """Amplitude gain of a forward-backward digital Butterworth section at f.

    Analog Butterworth: |H|^2 = 1 / (1 + (f / fc)^(2n)); filtfilt applies |H| twice,
    so the amplitude gain is |H|^2. scipy designs digital filters by the bilinear
    transform with the corner prewarped, which maps f to tan(pi f dt): the digital
    gain is the analog formula with f -> tan(pi f dt). (Unwarped, the 40 Hz gain at
    200 Hz sampling would be 0.023 instead of 0.011.)
    """
    r = math.tan(math.pi * f * dt) / math.tan(math.pi * fc * dt)
    if kind == "high":
        r = 1.0 / r
    return 1.0 / (1.0 + r ** (2 * n))


def _fit_sines(t: np.ndarray, y: np.ndarray, freqs: list[float]) -> list[tuple[float, float]]:
    """Least-squares amplitude and phase (y ~ amp sin(2 pi f t + phase)) per frequency."""
    cols = [np.ones_like(t)]
    for f in freqs:
        cols += [np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t)]
    c, *_ = np.linalg.lstsq(np.array(cols).T, y, rcond=None)
    return [(math.hypot(c[1 + 2 * i], c[2 + 2 * i]), math.atan2(c[2 + 2 * i], c[1 + 2 * i])) for i in range(len(freqs))]


def test_bandpass_gain_and_zero_phase():
    dt, n = 0.005, 4  # 200 Hz sampling, Nyquist 100 Hz
    t = np.arange(0.0, 300.0, dt)  # 6 cycles of the 0.02 Hz component
    freqs, amps, phases = [0.02, 2.0, 40.0], [1.0, 0.5, 0.3], [0.3, 0.7, 1.1]
    x = sum(a * np.sin(2 * np.pi * f * t + p) for f, a, p in zip(freqs, amps, phases, strict=True))
    y = bandpass(x, dt, 0.1, 25.0, order=n)
    assert y.shape == x.shape
    mid = (t > 100) & (t < 200)  # away from the end transients
    fitted = _fit_sines(t[mid], y[mid], freqs)
    for f, a, p, (amp, ph) in zip(freqs, amps, phases, fitted, strict=True):
        expected = _butter_gain_filtfilt(f, 0.1, n, dt, "high") * _butter_gain_filtfilt(f, 25.0, n, dt, "low")
        assert amp / a == pytest.approx(expected, rel=0.01), f
        assert abs(ph - p) < 1e-6, f  # zero phase
    amp2 = fitted[1][0] / amps[1]
    assert abs(amp2 - 1) < 0.01  # the 2 Hz component kept within 1 %
    assert fitted[0][0] / amps[0] < 1e-5 and fitted[2][0] / amps[2] < 0.02  # others killed


def test_bandpass_one_sided():
    dt = 0.01
    t = np.arange(0.0, 60.0, dt)
    x = np.sin(2 * np.pi * 0.05 * t) + np.sin(2 * np.pi * 10 * t)
    hp = bandpass(x, dt, 1.0, None)
    lp = bandpass(x, dt, None, 1.0)
    mid = (t > 20) & (t < 40)
    (a_lo_hp, _), (a_hi_hp, _) = _fit_sines(t[mid], hp[mid], [0.05, 10.0])
    (a_lo_lp, _), (a_hi_lp, _) = _fit_sines(t[mid], lp[mid], [0.05, 10.0])
    assert a_hi_hp == pytest.approx(_butter_gain_filtfilt(10, 1, 4, dt, "high"), rel=1e-3)
    assert a_lo_hp < 1e-6
    assert a_lo_lp == pytest.approx(_butter_gain_filtfilt(0.05, 1, 4, dt, "low"), rel=1e-3)
    assert a_hi_lp < 1e-6


def test_bandpass_rejects_corners_above_nyquist():
    with pytest.raises(InputError, match="Nyquist"):
        bandpass(np.zeros(100), 0.01, 0.1, 60.0)
    with pytest.raises(InputError, match="below high corner"):
        bandpass(np.zeros(100), 0.01, 5.0, 2.0)


# --------------------------------------------------------------------------- response spectrum


def _smooth_signal(t: np.ndarray) -> np.ndarray:
    """A smooth, broadband-ish, enveloped acceleration (m/s^2), analytic in t."""
    env = (t / 2.0) ** 2 * np.exp(-t / 2.0)
    return env * (
        1.2 * np.sin(2 * np.pi * 0.7 * t + 0.2)
        + 0.8 * np.sin(2 * np.pi * 2.3 * t + 1.0)
        + 0.5 * np.sin(2 * np.pi * 5.1 * t + 2.0)
    )


def test_response_spectrum_matches_solve_ivp():
    dt, zeta = 0.005, 0.05
    t = np.arange(0.0, 12.0, dt)
    acc = _smooth_signal(t)
    periods = np.array([0.2, 0.8, 2.5])
    sa = response_spectrum(acc, dt, periods, zeta)
    for period, got in zip(periods, sa, strict=True):
        w = 2 * np.pi / period

        def rhs(tt, y, w=w):
            return [y[1], -_smooth_signal(np.array(tt)) - 2 * zeta * w * y[1] - w * w * y[0]]

        sol = solve_ivp(rhs, (0.0, t[-1]), [0.0, 0.0], t_eval=t, rtol=1e-10, atol=1e-12, method="DOP853", max_step=dt)
        ref = w * w * np.max(np.abs(sol.y[0]))
        assert got == pytest.approx(ref, rel=0.01), period


def test_response_spectrum_matches_lsim_exactly():
    # scipy.signal.lsim (interp=True) integrates the state-space model exactly for an
    # input linear between samples: the same assumption as Nigam & Jennings.
    rng = np.random.default_rng(1)
    dt, zeta = 0.01, 0.05
    acc = rng.standard_normal(1500)
    acc[0] = 0.4  # a record that does not start at zero
    periods = np.array([0.03, 0.3, 1.0, 4.0])
    sa = response_spectrum(acc, dt, periods, zeta)
    t = dt * np.arange(acc.size)
    for period, got in zip(periods, sa, strict=True):
        w = 2 * np.pi / period
        ss = signal.StateSpace([[0, 1], [-w * w, -2 * zeta * w]], [[0], [-1]], [[1, 0]], [[0]])
        # PEER's rule: below 10 dt the peak is read on a grid of m = ceil(10 dt / T) steps per sample
        # step, the input linear in between (0.03 s: m = 4; the others keep the record's grid)
        m = max(1, math.ceil(10 * dt / period - 1e-9))
        t_fine = dt / m * np.arange((acc.size - 1) * m + 1)
        _, u, _ = signal.lsim(ss, np.interp(t_fine, t, acc), t_fine, interp=True)
        assert got == pytest.approx(w * w * np.max(np.abs(u)), rel=1e-8), period


def test_response_spectrum_resonance_amplification():
    # Harmonic input at the oscillator's frequency: steady amplitude
    # u = A / (w^2 * 2 zeta), so Sa = w^2 max|u| -> A / (2 zeta).
    dt, zeta, period, amp = 0.002, 0.05, 0.5, 0.7
    t = np.arange(0.0, 40.0, dt)  # transient decays as exp(-zeta w t): e^-25 by the end
    acc = amp * np.sin(2 * np.pi / period * t)
    sa = response_spectrum(acc, dt, [period], zeta)[0]
    assert sa == pytest.approx(amp / (2 * zeta), rel=0.01)


def test_response_spectrum_zero_period_is_pga_and_validation():
    acc = np.array([0.0, 0.3, -0.9, 0.2, 0.0])
    assert response_spectrum(acc, 0.01, [0.0])[0] == pytest.approx(0.9)
    with pytest.raises(InputError, match="damping"):
        response_spectrum(acc, 0.01, [1.0], damping=1.0)
    with pytest.raises(InputError, match="periods"):
        response_spectrum(acc, 0.01, [-1.0])


# --------------------------------------------------------------------------- fidelity


def test_fidelity_identical_and_half():
    dt = 0.01
    t = np.arange(0.0, 20.0, dt)
    target = _smooth_signal(t)
    same = fidelity(target, target, dt)
    assert same["pga_ratio"] == 1.0 and same["rms_error"] == 0.0
    assert same["correlation"] == pytest.approx(1.0)
    assert same["spectrum_ratio"]["ratio_min"] == pytest.approx(1.0)
    half = fidelity(target, 0.5 * target, dt, periods=[0.1, 0.5, 1.0])
    # Linear measures of a half-amplitude copy: exactly 0.5 (spectra are linear).
    assert half["pga_ratio"] == pytest.approx(0.5)
    assert half["rms_error_rel"] == pytest.approx(0.5)
    assert half["correlation"] == pytest.approx(1.0)
    sr = half["spectrum_ratio"]
    assert sr["ratio_min"] == pytest.approx(0.5) and sr["ratio_max"] == pytest.approx(0.5)
    assert sr["periods_s"] == [0.1, 0.5, 1.0] and len(sr["target_Sa"]) == 3
    with pytest.raises(InputError, match="achieved_accel"):
        fidelity(target, target[:-1], dt)


def test_sa_within_10pct_counts_the_ordinates_inside_the_band():
    """Spectra are linear: a copy scaled by c has every ordinate at ratio c. Low-passing a broadband signal
    lowers only the short-period ordinates: the share is that of the periods left within 10 %, counted here
    from the two spectra themselves."""
    dt = 0.01
    t = np.arange(0.0, 20.0, dt)
    target = _smooth_signal(t)
    for c, share in ((1.0, 1.0), (1.09, 1.0), (0.91, 1.0), (1.11, 0.0), (0.5, 0.0)):
        assert fidelity(target, c * target, dt)["sa_within_10pct"] == share, c
    rng = np.random.default_rng(1)
    noise = rng.standard_normal(t.size)
    smooth = np.convolve(noise, np.ones(9) / 9, mode="same")  # a 9-sample moving mean: kills the short periods
    f = fidelity(noise, smooth, dt)
    sr = f["spectrum_ratio"]
    ratio = np.array(sr["achieved_Sa"]) / np.array(sr["target_Sa"])
    assert f["sa_within_10pct"] == np.count_nonzero(np.abs(ratio - 1) <= 0.1) / ratio.size
    assert 0.0 < f["sa_within_10pct"] < 1.0


def test_compare_displacement_analytic():
    d2 = np.sin(np.linspace(0, 6, 500))
    c = compare_displacement(2 * d2, d2)
    assert c["peak_ratio"] == pytest.approx(2.0)
    assert c["peak_1"] == pytest.approx(2 * c["peak_2"])
    assert c["rms_diff_rel"] == pytest.approx(1.0)
    assert c["correlation"] == pytest.approx(1.0)
    assert compare_displacement(-d2, d2)["correlation"] == pytest.approx(-1.0)


# --------------------------------------------------------------------------- resample


def test_resample_poly_upsampling_matches_analytic_sine():
    dt = 0.01
    t = np.arange(0.0, 10.0 + dt / 2, dt)
    x = np.sin(2 * np.pi * 1.5 * t)
    tn, xn = resample(t, x, 250.0)  # ratio 5/2: polyphase path
    assert tn[0] == 0.0 and tn[-1] == pytest.approx(10.0) and np.allclose(np.diff(tn), 0.004)
    mid = (tn > 1) & (tn < 9)
    assert np.max(np.abs(xn[mid] - np.sin(2 * np.pi * 1.5 * tn[mid]))) < 1e-3


@pytest.mark.parametrize("rate", [50.0, 20 * math.pi])  # rational (poly) and not (spline)
def test_resample_downsampling_is_anti_aliased(rate):
    dt = 0.005
    t = np.arange(0.0, 20.0, dt)
    slow = np.sin(2 * np.pi * 2.0 * t)
    x = slow + 0.5 * np.sin(2 * np.pi * 40.0 * t)  # 40 Hz is above the new Nyquist
    tn, xn = resample(t, x, rate)
    assert np.allclose(np.diff(tn), 1 / rate)
    mid = (tn > 2) & (tn < 18)
    # Plain sampling would alias the 40 Hz part at full amplitude (0.5).
    assert np.max(np.abs(xn[mid] - np.sin(2 * np.pi * 2.0 * tn[mid]))) < 0.01


def test_resample_t_end_and_errors():
    t = 0.01 * np.arange(101)
    tn, xn = resample(t, np.cos(t), 100.0, t_end=0.5)
    assert tn.size == 51 and tn[-1] == pytest.approx(0.5)
    with pytest.raises(InputError, match="t_end"):
        resample(t, np.cos(t), 100.0, t_end=2.0)
    with pytest.raises(InputError, match="method"):
        resample(t, np.cos(t), 100 / math.e, method="poly")


# --------------------------------------------------------------------------- similitude


def test_similitude_default_is_froude():
    sim = Similitude(length_scale=0.04)
    assert sim.resolved_time_scale() == pytest.approx(0.2)
    f = sim.factors()
    assert f == pytest.approx({"length": 0.04, "time": 0.2, "velocity": 0.2, "acceleration": 1.0})
    assert Similitude().factors() == {"length": 1.0, "time": 1.0, "velocity": 1.0, "acceleration": 1.0}


def test_similitude_explicit_and_amplitude():
    f = Similitude(length_scale=0.1, time_scale=0.5).factors()
    assert f["velocity"] == pytest.approx(0.2) and f["acceleration"] == pytest.approx(0.4)
    f = Similitude(amplitude_scale=0.5).factors()  # plain record scaling, T = 1
    assert f == pytest.approx({"length": 0.5, "time": 1.0, "velocity": 0.5, "acceleration": 0.5})
    f = Similitude(amplitude_scale=2.0, time_scale=0.5).factors()
    assert f["acceleration"] == pytest.approx(2.0) and f["length"] == pytest.approx(0.5)


def test_scale_keeps_acceleration_under_default_similitude():
    dt = 0.01
    acc = _smooth_signal(np.arange(0.0, 10.0, dt))
    g = process(acc, dt)
    s = scale(g, Similitude(length_scale=0.09))
    np.testing.assert_allclose(s.accel, g.accel)
    np.testing.assert_allclose(s.disp, 0.09 * g.disp)
    np.testing.assert_allclose(s.vel, 0.3 * g.vel)
    np.testing.assert_allclose(s.t, 0.3 * g.t)
    assert s.dt == pytest.approx(0.003)
    assert s.settings["similitude"]["factors"]["length"] == pytest.approx(0.09)
    assert s.settings["processing"] == g.settings["processing"]
    # Table-time histories stay consistent: integrating the scaled acceleration with
    # the scaled step gives the scaled displacement.
    _, d = integrate(s.accel, s.dt)
    np.testing.assert_allclose(d, s.disp, atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"length_scale": 0.0}, "similitude.length_scale"),
        ({"length_scale": -1.0}, "similitude.length_scale"),
        ({"time_scale": float("nan")}, "similitude.time_scale"),
        ({"amplitude_scale": -2.0}, "similitude.amplitude_scale"),
        ({"amplitude_scale": 2.0, "length_scale": 0.5}, "similitude.amplitude_scale"),
    ],
)
def test_similitude_validation_names_field(kwargs, field):
    with pytest.raises(InputError, match=field.replace(".", r"\.")):
        Similitude(**kwargs).validate()


# --------------------------------------------------------------------------- settings


def test_settings_to_dict_is_json_friendly():
    import json

    d = ProcessingSettings().to_dict()
    assert d["bandpass_hz"] == [0.1, 25.0]
    assert json.loads(json.dumps(d)) == d
    assert ProcessingSettings.from_dict(d) == ProcessingSettings()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"bandpass_hz": (30.0, 25.0)}, "processing.bandpass_hz: low corner 30 Hz must be below high corner 25 Hz"),
        (
            {"bandpass_hz": (0.1, 60.0)},
            "processing.bandpass_hz: high corner 60 Hz must be below the record's Nyquist frequency 50 Hz",
        ),
        ({"bandpass_hz": (None, None)}, "processing.bandpass_hz: low and high corners"),
        ({"bandpass_hz": (-0.1, 25.0)}, "processing.bandpass_hz: low corner must be"),
        ({"taper_fraction": 0.7}, "processing.taper_fraction: must be a number 0..0.5"),
        ({"filter_order": 0}, "processing.filter_order: must be an integer 1..12"),
        ({"baseline_order": 2.5}, "processing.baseline_order: must be an integer 0..10"),
        ({"displacement_baseline_order": 1}, "processing.displacement_baseline_order: must be an integer 2..10"),
        ({"pad_s": -1.0}, "processing.pad_s: must be a number >= 0"),
        ({"demean": "yes"}, "processing.demean: must be true or false"),
    ],
)
def test_settings_validate_messages(kwargs, message):
    with pytest.raises(InputError) as err:
        ProcessingSettings(**kwargs).validate(dt=0.01)
    assert message in str(err.value)


def test_settings_from_dict_unknown_key_suggests():
    with pytest.raises(InputError, match=r"processing\.taper_frac.*did you mean 'taper_fraction'"):
        ProcessingSettings.from_dict({"taper_frac": 0.1})


def test_process_checks_nyquist_of_the_record():
    with pytest.raises(InputError, match="Nyquist frequency 20 Hz"):
        process(np.zeros(1000), 0.025)  # default high corner 25 Hz >= 20 Hz


# --------------------------------------------------------------------------- real record


def _load_peer(path: Path) -> tuple[np.ndarray, float]:
    """Tiny NGA-West2 reader: 4 header lines, NPTS/DT on line 4, then values."""
    lines = path.read_text().splitlines()
    card = lines[3].upper()
    npts = int(card.split("NPTS=")[1].split(",")[0])
    dt = float(card.split("DT=")[1].split()[0])
    values = np.array(" ".join(lines[4:]).split(), dtype=float)
    assert values.size == npts
    return values, dt


def test_process_el_centro_against_peer_displacement(records_dir):
    at2 = records_dir / "RSN6_IMPVALL.I_I-ELC180.AT2"
    dt2 = records_dir / "RSN6_IMPVALL.I_I-ELC180.DT2"
    acc_g, dt = _load_peer(at2)
    disp_cm, dt_d = _load_peer(dt2)
    assert dt == dt_d and acc_g.size == disp_cm.size
    peer = disp_cm / 100.0

    # Standard practice: demean, quadratic baseline, 5 % taper, acausal Butterworth
    # 0.1-25 Hz order 4 with zero pads (the defaults), and in the second run the PEER
    # NGA displacement baseline (6th-order polynomial without constant/linear terms).
    runs = {
        "defaults": ProcessingSettings(),
        "defaults + displacement baseline 6": ProcessingSettings(displacement_baseline_order=6),
    }
    for name, settings in runs.items():
        g = process(acc_g * G, dt, settings)
        assert isinstance(g, Ground) and g.disp.size == acc_g.size
        assert g.vel[0] == 0.0 and g.disp[0] == 0.0
        c = compare_displacement(g.disp, peer)
        print(
            f"\nEl Centro 1940 180, {name}: peak ours {100 * c['peak_1']:.2f} cm vs PEER "
            f"{100 * c['peak_2']:.2f} cm (ratio {c['peak_ratio']:.3f}), correlation "
            f"{c['correlation']:.3f}, rms diff {100 * c['rms_diff']:.2f} cm "
            f"({c['rms_diff_rel']:.2f} of PEER's rms), end disp {100 * g.disp[-1]:.2f} cm"
        )
        # A loose, physical resemblance only: the same motion, not the same numbers.
        assert c["correlation"] > 0.8
        assert 1 / 1.5 < c["peak_ratio"] < 1.5

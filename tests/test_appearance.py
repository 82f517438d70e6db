"""Colours of the visible cooking state."""

import numpy as np
import pytest

from elden_kitchen import appearance as ap
from elden_kitchen.cooking import MeatballStatus

RAW, COOKED, OVER = MeatballStatus.RAW, MeatballStatus.COOKED, MeatballStatus.OVERCOOKED


def _luma(rgba):
    return float(0.2126 * rgba[0] + 0.7152 * rgba[1] + 0.0722 * rgba[2])


@pytest.mark.parametrize(
    "rgba",
    [
        ap.burner_rgba(0.0),
        ap.burner_rgba(0.5),
        ap.butter_rgba(1.0),
        ap.meatball_rgba(0.3, RAW),
        ap.meatball_rgba(0.0, OVER),
    ],
)
def test_colours_are_float32_rgba_in_unit_range(rgba):
    assert rgba.shape == (4,) and rgba.dtype == np.float32
    assert np.all((rgba >= 0) & (rgba <= 1))


def test_the_burner_glows_with_heat():
    assert ap.burner_emission(0.0) == 0.0
    assert ap.burner_emission(1.0) == pytest.approx(ap.BURNER_MAX_EMISSION)
    heats = np.linspace(0, 1, 11)
    reds = [ap.burner_rgba(h)[0] for h in heats]
    glows = [ap.burner_emission(h) for h in heats]
    assert reds == sorted(reds) and glows == sorted(glows) and reds[-1] > 3 * reds[0]
    np.testing.assert_allclose(ap.burner_rgba(1.0), ap.BURNER_HOT, atol=1e-7)


def test_butter_fades_as_it_melts_but_stays_visible():
    alphas = [ap.butter_rgba(m)[3] for m in np.linspace(0, 1, 11)]
    assert alphas[0] == 1.0 and alphas == sorted(alphas, reverse=True)
    assert 0.2 < alphas[-1] < 0.8


def test_meatball_goes_raw_pink_to_cooked_brown_to_charred_black():
    raw, cooked = ap.meatball_rgba(0.0, RAW), ap.meatball_rgba(1.0, COOKED)
    charred = ap.meatball_rgba(0.4, OVER)
    np.testing.assert_allclose(raw, ap.MEATBALL_RAW, atol=1e-7)
    np.testing.assert_allclose(cooked, ap.MEATBALL_COOKED, atol=1e-7)
    assert raw[0] > raw[2] > raw[1] * 0.9  # pink: red first, some blue
    assert _luma(raw) > _luma(ap.meatball_rgba(0.5, RAW)) > _luma(cooked) > _luma(charred)
    assert _luma(charred) < 0.1
    np.testing.assert_array_equal(ap.meatball_rgba(1.0, OVER), charred)

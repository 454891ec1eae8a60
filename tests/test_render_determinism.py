"""The specular render is the same bits on every run, and never negative.

Datasets promise byte-identical images for the same seed, and the sensor rejects negative
irradiance, so both properties are part of the renderer's contract.
"""

import pytest

from cornersim.render import RenderParams, render


@pytest.mark.parametrize("pose", [(10.0, 20.0, 0.0), (200.0, 0.1, 15.0), (75.0, 15.0, -30.0)])
def test_same_bits_every_run_and_non_negative(pose):
    params = RenderParams(phi_deg=pose[0], theta_deg=pose[1], gamma_deg=pose[2],
                          width=160, height=160, pixel_mm=0.16)
    first, _ = render(params)
    for _ in range(3):
        again, _ = render(params)
        assert again.tobytes() == first.tobytes()
    assert first.min() >= 0.0
    # The polygon is in the field at the TIR level T^2 = 0.92 (all three poses are below the
    # n = 1.51 TIR threshold of 20 deg).
    assert first.max() > 0.5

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


@pytest.mark.parametrize("pose", [(10.0, 20.0, 0.0), (120.0, 10.0, 20.0)])
def test_packed_leaves_are_the_per_slot_leaves(monkeypatch, pose):
    # The trace kernel keeps each cell's first PACKED_LEAVES accepted leaves (leaves.Packed);
    # with no registers every leaf comes from the per-slot entries (the unpacked path). Both
    # must give the same bits, also where a cell accepts more leaves than the registers hold
    # (one register: the primary image and a ghost in one cell), with wide acceptance and
    # five round trips for many accepted slots.
    from cornersim.render import leaves  # where pack_leaves reads PACKED_LEAVES

    params = RenderParams(phi_deg=pose[0], theta_deg=pose[1], gamma_deg=pose[2], width=96,
                          height=96, pixel_mm=0.2, round_trips=5, acceptance_deg=2.0)
    packed, _ = render(params)
    for registers in (0, 1):
        monkeypatch.setattr(leaves, "PACKED_LEAVES", registers)
        unpacked, _ = render(params)
        assert unpacked.tobytes() == packed.tobytes()
    assert packed.max() > 0.5

"""Polarisation of the returned light: Fresnel amplitudes, the six trips' Jones matrices and the
per-sector levels behind polarisers and wave plates (numpy only; docs/polarization.md)."""

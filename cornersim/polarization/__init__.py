"""Polarisation and spectrum options (CLI parsing), source spectra with their wavelength
quadrature, and the Jones reference of the sector levels (docs/polarization.md)."""

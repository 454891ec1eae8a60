"""Whole-polygon measurement through the optics (diffraction-limited images).

- :mod:`solver.imagefit.polygon_ft`: analytic Fourier transform of a polygon and its vertex
  derivatives.
- :mod:`solver.imagefit.lines`: polygons as half-plane intersections (vertices, derivatives,
  clipping to depth strips).
- :mod:`solver.imagefit.model`: the pixel-integrated image through an OTF (incoherent) or an
  amplitude transfer (coherent).
- :mod:`solver.imagefit.ghost`: the first ghost return of the uncoated entrance face.
- :mod:`solver.imagefit.defocus`: the tilted face's depth in the model (incoherent light).
- :mod:`solver.imagefit.fit`: :func:`measure_polygon_optics`, the Levenberg-Marquardt fit of
  all lines and levels, returning a :class:`solver.measure.PolygonMeasurement`.

See docs/imagefit.md.
"""

"""cornersim: physically based simulation of the light a cube-corner retroreflector returns.

Pipeline, in fixed order: pose -> scene -> render (EXR) -> sense (DN image) -> measure -> invert
-> score. The measuring and inverting stages live in the stand-alone :mod:`solver` package.
"""

__version__ = "0.1.0"

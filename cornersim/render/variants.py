"""Choice of the Mitsuba variant the renderer runs in.

:func:`select_variant` points Dr.Jit at a usable libLLVM first (:mod:`cornersim.render.llvm`),
since that must happen before the first import of ``drjit`` or ``mitsuba``.
"""

from __future__ import annotations

from cornersim.errors import CornersimError

#: Variants tried, in order, when none is requested.
DEFAULT_VARIANTS = ("llvm_ad_mono", "llvm_ad_rgb", "scalar_rgb")


def select_variant(requested: str | None = None) -> str:
    """Set and return the Mitsuba variant: ``requested``, else the first that works of
    :data:`DEFAULT_VARIANTS`.

    Raises
    ------
    CornersimError
        If the requested variant is not compiled in or does not work, or none does.
    """
    from cornersim.render.llvm import configure_llvm

    configure_llvm()  # must precede the first import of drjit / mitsuba
    import mitsuba as mi

    available = mi.variants()
    candidates = [requested] if requested else list(DEFAULT_VARIANTS)
    errors = []
    for v in candidates:
        if v not in available:
            errors.append(f"{v}: not available (have {', '.join(available)})")
            continue
        try:
            mi.set_variant(v)
            if not v.startswith("scalar"):
                import drjit as dr

                probe = dr.sum(mi.Float([1.0, 2.0]))
                dr.eval(probe)
            return v
        except Exception as exc:  # noqa: BLE001 - any backend failure means "does not work"
            errors.append(f"{v}: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}")
    raise CornersimError("no usable Mitsuba variant: " + "; ".join(errors))

"""The ``field.texture`` node (entry point ``texture = "fabflow.nodes.field.texture_nodes"``)."""

from __future__ import annotations

from typing import Annotated, Literal

from fabflow.engine import Context, NodeError, Range, node
from fabflow.nodes.field import texture as tex
from fabflow.nodes.types import Mesh, ScalarField

__all__ = ["texture"]


@node("field.texture", version=1, reads=("image",))
def texture(mesh: Mesh, *, letter: str = "S", image: str = "",
            axis: Literal["fit", "x", "y", "z"] = "fit",
            fit: Literal["contain", "stretch"] = "contain",
            scale: Annotated[float, Range(0.01, 10.0)] = 0.8,
            center: list = None,
            falloff: Annotated[float, Range(0.0, 1.0)] = 0.05,
            invert: bool = False, front_only: bool = False,
            resolution: Annotated[int, Range(16, 4096)] = 256,
            ctx: Context = None) -> ScalarField:
    """A letter or a greyscale image projected onto the mesh: per-vertex values in [0, 1].

    mesh: the surface to texture
    letter: character(s) drawn with DejaVu Sans Bold (used when no image is given)
    image: greyscale/colour image file (PNG); its luminance is the value (white = 1)
    axis: projection direction: fit (best-fit plane), x, y (seen from -y) or z (from above)
    fit: contain (keep the picture's aspect ratio inside the mesh bounds) or stretch
    scale: size of the picture as a fraction of the projected mesh bounds
    center: [cu, cv] picture centre as fractions of the projected bounds (default [0.5, 0.5])
    falloff: width of the smooth edge as a fraction of the picture height (0: hard edge)
    invert: 1 - value for images (dark strokes on white paper become 1)
    front_only: zero on vertices facing away from the projection direction
    resolution: raster pixels along the letter's longer side
    """
    ctx = ctx or Context()
    try:
        if image:
            try:
                path = ctx.resolve_path(image)
            except PermissionError as e:
                raise NodeError(str(e)) from None
            raster = tex.image_raster(path, falloff=falloff, invert=invert)
            label = f"texture {image}"
        else:
            raster = tex.letter_raster(letter, resolution=resolution, falloff=falloff)
            label = f"texture {letter}"
        c = (0.5, 0.5) if center is None else tuple(float(x) for x in center)
        if len(c) != 2:
            raise ValueError(f"center must be [cu, cv], got {center!r}")
        ctx.progress(0.5, "sampling")
        values, frame = tex.texture_values(mesh.vertices, mesh.faces, raster, axis=axis,
                                           fit=fit, scale=scale, center=c,
                                           front_only=front_only)
    except ValueError as e:
        raise NodeError(f"field.texture: {e}") from None
    if values.max(initial=0.0) <= 0.0:
        ctx.warn("field.texture: the picture misses the mesh (all values 0); check axis, "
                 "scale and center")
    return ScalarField(values, "vertex", mesh, name=label)

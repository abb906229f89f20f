r"""Colour and image output, once for the package: sRGB both ways, exposure, tone mapping, PNGs.

Inside the package every image is linear RGB (proportional to radiance); sRGB appears only when
8-bit images are read or written.  The transfer function is the one of IEC 61966-2-1 (sRGB):

.. math::
    V = \begin{cases} 12.92\,L & L \le 0.0031308 \\ 1.055\,L^{1/2.4} - 0.055 & \text{else}
        \end{cases}, \qquad
    L = \begin{cases} V / 12.92 & V \le 0.04045 \\ \left(\frac{V + 0.055}{1.055}\right)^{2.4}
        & \text{else} \end{cases}

(:func:`linear_to_srgb`, :func:`srgb_to_linear`; :func:`linear_to_srgb8` quantises to 8 bits).
:func:`tonemap` is the whole display path: an exposure (a number, or ``"auto"`` from
:func:`percentile_exposure`), clipping to [0, 1], the sRGB curve, 8 bits.  :func:`png_bytes` is
the one PNG encoder (8- or 16-bit, in memory); :func:`write_png` writes its bytes through a
temporary sibling renamed into place, so a reader never sees half a file.  (The simulated
camera's own auto-exposure, which picks exposure times and ISO for a flash photo, is
:func:`uvbrdf.capture.simulator.hand_held.flash_exposure`.)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.errors import UvbrdfError

__all__ = ["srgb_to_linear", "linear_to_srgb", "linear_to_srgb8", "gamma22_to_linear",
           "linear_to_gamma22", "percentile_exposure", "tonemap", "png_bytes", "write_png"]


def srgb_to_linear(v: ArrayLike) -> NDArray[np.float32]:
    """The sRGB EOTF (IEC 61966-2-1): encoded values in [0, 1] to linear.

    Parameters
    ----------
    v : array_like
        sRGB-encoded values in [0, 1] (8-bit codes divided by 255).

    Returns
    -------
    ndarray, float32, linear values.

    Examples
    --------
    >>> [round(float(x), 5) for x in srgb_to_linear([0.0, 0.04045, 0.5, 1.0])]
    [0.0, 0.00313, 0.21404, 1.0]
    """
    v = np.asarray(v, dtype=np.float64)
    out = np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)
    return out.astype(np.float32)


def _encode(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """The sRGB OETF on values already clipped to [0, 1], float64."""
    return np.where(v <= 0.0031308, v * 12.92, 1.055 * np.power(v, 1 / 2.4) - 0.055)


def linear_to_srgb(v: ArrayLike) -> NDArray[np.float32]:
    """Inverse of :func:`srgb_to_linear` (IEC 61966-2-1; values clipped to [0, 1] first).

    Parameters
    ----------
    v : array_like
        Linear values; outside [0, 1] they are clipped.

    Returns
    -------
    ndarray, float32, sRGB-encoded values in [0, 1].

    Examples
    --------
    >>> round(float(linear_to_srgb(srgb_to_linear(0.3))), 6)
    0.3
    """
    v = np.clip(np.asarray(v, dtype=np.float64), 0.0, 1.0)
    return _encode(v).astype(np.float32)


def linear_to_srgb8(img: ArrayLike) -> NDArray[np.uint8]:
    """Encode linear values in [0, 1] (clipped) as 8-bit sRGB codes (IEC 61966-2-1).

    Parameters
    ----------
    img : array_like
        Linear values, any shape.

    Returns
    -------
    ndarray, uint8, same shape.

    Examples
    --------
    >>> linear_to_srgb8([0.0, 0.0031308, 0.2159, 1.0, 2.0])
    array([  0,  10, 128, 255, 255], dtype=uint8)
    """
    x = np.clip(np.asarray(img, dtype=np.float64), 0.0, 1.0)
    return np.round(_encode(x) * 255.0).astype(np.uint8)


def percentile_exposure(img: ArrayLike, percentile: float = 99.0,
                        mask: ArrayLike | None = None) -> float:
    """Exposure (a gain) that maps the given percentile of an image's max channel to white.

    The max over the colour channels of every (masked, finite, positive) pixel is taken, its
    ``percentile`` found, and ``1 / that`` returned (1.0 when nothing is positive): the
    brightest ``100 - percentile`` % of the pixels then clip, as in an auto-exposed photograph.

    Parameters
    ----------
    img : array_like, (..., 3)
        Linear image.
    percentile : float
        In [0, 100].
    mask : array_like of bool, (...), optional
        Pixels to consider.

    Returns
    -------
    float

    Examples
    --------
    >>> percentile_exposure(np.full((2, 2, 3), 4.0))
    0.25
    """
    if not 0.0 <= float(percentile) <= 100.0:
        raise UvbrdfError(f"percentile_exposure: percentile must be in [0, 100], got {percentile}")
    a = np.asarray(img, dtype=np.float64)
    m = a.max(axis=-1)
    if mask is not None:
        m = m[np.asarray(mask, dtype=bool)]
    m = m[np.isfinite(m) & (m > 0)]
    if m.size == 0:
        return 1.0
    p = float(np.percentile(m, percentile))
    return 1.0 / p if p > 0 else 1.0


def tonemap(img: ArrayLike, exposure: float | str = 1.0) -> NDArray[np.uint8]:
    """Linear image -> 8-bit sRGB: multiply by ``exposure``, clip to [0, 1], apply the sRGB curve.

    Parameters
    ----------
    img : array_like
        Linear image.
    exposure : float or ``"auto"``
        A gain, or ``"auto"`` for :func:`percentile_exposure` (99th percentile -> white).

    Returns
    -------
    ndarray, uint8, same shape.

    Examples
    --------
    >>> tonemap(np.array([[[0.5, 1.0, 4.0]]]), exposure=0.5)
    array([[[137, 188, 255]]], dtype=uint8)
    """
    a = np.asarray(img, dtype=np.float64)
    if isinstance(exposure, str):
        if exposure != "auto":
            raise UvbrdfError(f"tonemap: exposure must be a number or 'auto', got {exposure!r}")
        e = percentile_exposure(a)
    else:
        e = float(exposure)
    return linear_to_srgb8(a * e)


def png_bytes(img: ArrayLike, dpi: float | None = None, exif: bytes | None = None,
              optimize: bool = False, compress_level: int = 6) -> bytes:
    """Encode an 8- or 16-bit image as PNG in memory: the one PNG encoder of the package
    (:func:`write_png` writes its bytes; glTF textures and report images embed them).

    Parameters
    ----------
    img : array_like, (H, W), (H, W, 3) or (H, W, 4), uint8 or uint16
        Grey, RGB or RGBA, in that channel order.
    dpi : float, optional
        Resolution recorded in the file (8-bit only), e.g. for printing a target at 100 %.
    exif : bytes, optional
        An EXIF block to carry (8-bit only; a phone photo's, re-encoded).
    optimize, compress_level
        zlib effort (8-bit only): Pillow's ``optimize`` and ``compress_level`` (0-9).

    Returns
    -------
    bytes, a complete PNG file.

    Examples
    --------
    >>> import imageio.v3 as iio
    >>> data = png_bytes(np.full((2, 3, 3), 7, np.uint8))
    >>> data[:4], iio.imread(data, extension=".png").shape
    (b'\\x89PNG', (2, 3, 3))
    >>> import cv2
    >>> b16 = png_bytes(np.full((2, 2, 3), 40000, np.uint16))
    >>> int(cv2.imdecode(np.frombuffer(b16, np.uint8), cv2.IMREAD_UNCHANGED)[0, 0, 0])
    40000
    """
    a = np.asarray(img)
    if a.dtype not in (np.uint8, np.uint16) or not (
            a.ndim == 2 or (a.ndim == 3 and a.shape[-1] in (3, 4))):
        raise UvbrdfError(f"png_bytes: needs an 8- or 16-bit (H, W), (H, W, 3) or (H, W, 4) "
                          f"image, got {a.dtype} {a.shape}")
    if a.dtype == np.uint8:
        import io

        from PIL import Image

        kw: dict[str, object] = {} if dpi is None else {"dpi": (float(dpi), float(dpi))}
        if exif is not None:
            kw["exif"] = exif
        if optimize:
            kw["optimize"] = True
        elif compress_level != 6:
            kw["compress_level"] = int(compress_level)
        buf = io.BytesIO()
        Image.fromarray(np.ascontiguousarray(a)).save(buf, format="PNG", **kw)
        return buf.getvalue()
    if dpi is not None or exif is not None:
        raise UvbrdfError("png_bytes: a dpi or EXIF block is recorded in 8-bit images only")
    import cv2  # 16-bit colour: Pillow has no 16-bit RGB mode, OpenCV does (BGR order)

    b = a if a.ndim == 2 else a[..., [2, 1, 0, 3][: a.shape[-1]]]
    ok, data = cv2.imencode(".png", np.ascontiguousarray(b))
    if not ok:
        raise UvbrdfError(f"png_bytes: OpenCV cannot encode this {a.dtype} {a.shape} image")
    return data.tobytes()


def write_png(path: str | Path, img: ArrayLike, dpi: float | None = None,
              exif: bytes | None = None) -> Path:
    """Write an 8- or 16-bit image as PNG (:func:`png_bytes` to a temporary sibling, then renamed
    into place).

    Parameters
    ----------
    path : str or Path
        Destination; must end in ``.png``.  Missing parent folders are created.
    img : array_like, (H, W), (H, W, 3) or (H, W, 4), uint8 or uint16
        Grey, RGB or RGBA, in that channel order.
    dpi : float, optional
        Resolution recorded in the file (8-bit only), e.g. for printing a target at 100 %.
    exif : bytes, optional
        An EXIF block to carry (8-bit only).

    Returns
    -------
    Path, the file written.

    Examples
    --------
    >>> import tempfile, imageio.v3 as iio
    >>> p = write_png(Path(tempfile.mkdtemp()) / "a.png", np.full((2, 3, 3), 7, np.uint8))
    >>> iio.imread(p).shape, p.name
    ((2, 3, 3), 'a.png')
    >>> import cv2
    >>> q = write_png(p.with_name("b.png"), np.full((2, 2, 3), 40000, np.uint16))
    >>> cv2.imread(str(q), cv2.IMREAD_UNCHANGED).dtype, int(cv2.imread(str(q), -1)[0, 0, 0])
    (dtype('uint16'), 40000)
    """
    path = Path(path)
    a = np.asarray(img)
    if path.suffix.lower() != ".png":
        raise UvbrdfError(f"{path}: write_png writes .png files; change the suffix")
    if a.dtype not in (np.uint8, np.uint16) or not (
            a.ndim == 2 or (a.ndim == 3 and a.shape[-1] in (3, 4))):
        raise UvbrdfError(f"{path}: write_png needs an 8- or 16-bit (H, W), (H, W, 3) or "
                          f"(H, W, 4) image, got {a.dtype} {a.shape}")
    if (dpi is not None or exif is not None) and a.dtype != np.uint8:
        raise UvbrdfError(f"{path}: write_png records a dpi or EXIF for 8-bit images only")
    data = png_bytes(a, dpi=dpi, exif=exif)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".partial.png")
    try:
        try:
            tmp.write_bytes(data)
        except OSError as e:
            raise UvbrdfError(f"{path}: cannot write the PNG ({e.strerror}); check the folder "
                              "is writable") from e
        tmp.replace(path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def gamma22_to_linear(v: ArrayLike) -> NDArray[np.float32]:
    """Pure 2.2 power-law decoding, linear = v^2.2 (MaterialGAN's encoding, Guo et al. 2020;
    not the piecewise sRGB curve).

    Examples
    --------
    >>> [round(float(x), 5) for x in gamma22_to_linear([0.0, 0.5, 1.0])]
    [0.0, 0.21764, 1.0]
    """
    v = np.clip(np.asarray(v, dtype=np.float64), 0.0, None)
    return (v ** 2.2).astype(np.float32)


def linear_to_gamma22(v: ArrayLike) -> NDArray[np.float32]:
    """Inverse of :func:`gamma22_to_linear` (values clipped to [0, 1] first).

    Examples
    --------
    >>> round(float(linear_to_gamma22(gamma22_to_linear(0.3))), 6)
    0.3
    """
    v = np.clip(np.asarray(v, dtype=np.float64), 0.0, 1.0)
    return (v ** (1 / 2.2)).astype(np.float32)

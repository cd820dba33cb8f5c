"""How wrong a DEM's heights are: one figure per product, for the truth and for the fit.

The integrity benchmark (`batch.integrity`) builds its truth terrain as the DEM plus a random
relief of ``random_sigma_m`` RMS (`core.dem.relief`); the position fit's DEM error model reads
the same figure, so the error the benchmark makes and the error the fit allows for come from
one table. ``random_sigma_m`` is the 1-sigma of the height error at the scale of the product's
``effective_resolution_m`` and below (what changes the shape of a horizon), not a datum or a
regional offset.

* ``gld100`` (LROC WAC stereo, 100 m / 256 ppd): 20 m, effective resolution ~300 m. The LROC
  RDR page for WAC_GLD100 (Scholten et al. 2012, JGR 117, E00H17): "the resolution, in a
  formal sense, is probably close to 300 meters, and the accuracy of the elevations is
  estimated to be about 10 to 20 meters"; the upper end is used (a protection level must not
  rest on the optimistic one).
* ``lola`` (LOLA gridded, LDEM): 3.5 m, twice the posting. The laser's own heights are good to
  about 1 m (orbits, Mazarico et al. 2012), but a grid interpolates between tracks; 3.5 m is
  the "typical vertical accuracy ~3 to 4 m" Barker et al. 2016 (Icarus 273) give for the
  LOLA-based SLDEM2015.
* ``srtm`` (SRTM 1 arc-second, 30 m): 4.3 m, ~60 m. Farr et al. 2007 (Rev. Geophys. 45,
  RG2004), Table 4: relative height error 7.0 m at 90 % for North America, / 1.645.
* ``cop30`` (Copernicus DEM GLO-30): 2.4 m, ~30 m. Copernicus DEM Product Handbook: relative
  vertical accuracy < 4 m (90 % linear error) on slopes over 20 % (< 2 m on gentler ones),
  / 1.645.
* ``procedural`` (this project's generated terrain): 0 m. Exact by construction: the
  generated grid is the truth (use ``--truth-dem`` for a rougher truth).

`guess_product` names the product of a Terrain or a file from its name and metadata
(``SOURCE`` / ``GENERATOR`` tags); an explicit ``override`` always wins, and a DEM nobody
recognises is an error that says how to name it (no silent default: a wrong figure would
make the benchmark's truth and the fit's model both wrong).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from horizon_nav.core.dem.terrain import Terrain


@dataclass(frozen=True)
class VerticalAccuracy:
    """``product`` key of `PRODUCTS`; ``random_sigma_m`` the random height error (1 sigma,
    metres); ``source`` where the figure comes from; ``effective_resolution_m`` the smallest
    wavelength the product resolves (None: twice its posting)."""

    product: str
    random_sigma_m: float
    source: str
    effective_resolution_m: float | None = None
    description: str = ""

    def __post_init__(self) -> None:
        if not self.random_sigma_m >= 0.0:
            raise ValueError(f"random_sigma_m must be >= 0, got {self.random_sigma_m}")

    def resolution_m(self, posting_m: float) -> float:
        """The effective resolution, or twice the posting when the product does not state one."""
        if self.effective_resolution_m is None:
            return 2.0 * posting_m
        return max(self.effective_resolution_m, 2.0 * posting_m)


GLD100 = VerticalAccuracy(
    product="gld100",
    random_sigma_m=20.0,
    effective_resolution_m=300.0,
    description="LROC WAC stereo GLD100 (100 m, 256 ppd)",
    source="LROC RDR WAC_GLD100 page / Scholten et al. 2012 (JGR 117, E00H17): effective "
    "resolution ~300 m, elevation accuracy 'about 10 to 20 m'; the upper end",
)
LOLA = VerticalAccuracy(
    product="lola",
    random_sigma_m=3.5,
    description="LOLA gridded (LDEM, GDR)",
    source="Barker et al. 2016 (Icarus 273): 'typical vertical accuracy ~3 to 4 m' of the "
    "LOLA-based SLDEM2015; LOLA heights ~1 m, the grid interpolates between tracks",
)
SRTM = VerticalAccuracy(
    product="srtm",
    random_sigma_m=4.3,
    effective_resolution_m=60.0,
    description="SRTM 1 arc-second (30 m)",
    source="Farr et al. 2007 (Rev. Geophys. 45, RG2004) Table 4: relative height error "
    "7.0 m (90 %), North America, / 1.645",
)
COP30 = VerticalAccuracy(
    product="cop30",
    random_sigma_m=2.4,
    effective_resolution_m=30.0,
    description="Copernicus DEM GLO-30",
    source="Copernicus DEM Product Handbook: relative vertical accuracy < 4 m (LE90) on "
    "slopes > 20 %, / 1.645",
)
PROCEDURAL = VerticalAccuracy(
    product="procedural",
    random_sigma_m=0.0,
    description="horizon_nav.core.dem.procedural terrain",
    source="exact by construction: the generated grid is the truth",
)
PRODUCTS: Mapping[str, VerticalAccuracy] = {
    a.product: a for a in (GLD100, LOLA, SRTM, COP30, PROCEDURAL)
}
# (substring of a lower-cased name or tag, product), first match wins
_NAME_HINTS: tuple[tuple[str, str], ...] = (
    ("gld100", "gld100"),
    ("horizon_nav.core.dem.procedural", "procedural"),
    ("procedural", "procedural"),
    ("builtin", "procedural"),
    ("sldem", "lola"),
    ("ldem", "lola"),
    ("lola", "lola"),
    ("copernicus", "cop30"),
    ("glo-30", "cop30"),
    ("glo30", "cop30"),
    ("cop30", "cop30"),
    ("cop-dem", "cop30"),
    ("srtm", "srtm"),
)


def vertical_accuracy(product: str) -> VerticalAccuracy:
    """The table's row for ``product`` (a key of `PRODUCTS`)."""
    try:
        return PRODUCTS[product.lower()]
    except KeyError:
        raise ValueError(
            f"unknown DEM product {product!r}; known: {', '.join(sorted(PRODUCTS))}"
        ) from None


def _from_text(texts: list[str]) -> str | None:
    for text in texts:
        t = text.lower()
        for hint, product in _NAME_HINTS:
            if hint in t:
                return product
    return None


def guess_product(
    dem: Terrain | str | os.PathLike[str], *, override: str | None = None
) -> VerticalAccuracy:
    """The `VerticalAccuracy` of a Terrain (its first layer's name) or a DEM file (its name,
    then its ``SOURCE``, ``GENERATOR`` and description tags). ``override`` (a product key)
    wins. ``ValueError`` when nothing matches, naming the override to use."""
    if override is not None:
        return vertical_accuracy(override)
    if isinstance(dem, Terrain):
        texts = [layer.name for layer in dem.layers[:1]]
        label = dem.name
    else:
        texts = [Path(dem).name, *_file_tags(Path(dem))]
        label = str(dem)
    product = _from_text(texts)
    if product is None:
        raise ValueError(
            f"cannot tell which DEM product {label} is (name and tags name none of "
            f"{', '.join(sorted(PRODUCTS))}); name it with the product override "
            "(horizon-nav integrity --dem-product NAME)"
        )
    return PRODUCTS[product]


def _file_tags(path: Path) -> list[str]:
    """The metadata tags that may name a product (GeoTIFF tags, band descriptions)."""
    if not path.is_file() or path.suffix.lower() not in (".tif", ".tiff"):
        return []
    try:
        import rasterio

        with rasterio.open(path) as src:
            tags = src.tags()
            out = [
                str(tags.get(k, "")) for k in ("SOURCE", "GENERATOR", "TIFFTAG_IMAGEDESCRIPTION")
            ]
            out += [d for d in src.descriptions if d]
            return out
    except Exception:  # an unreadable file is for the loader to report
        return []

"""The on-disk layout of a dataset folder.

::

    DIR/
      dataset.json        full config, seed, versions, sample count, run facts (timings live here)
      config.json         the validated config the samples were made with (checked on --resume)
      metadata.jsonl      one line per sample; Hugging Face ``imagefolder`` reads it (file_name)
      labels.parquet      every label column, one row per sample
      images/000000.png   sensor image (DN; .tif for a noise-free float32 sensor)
      linear/000000.exr   irradiance (float32)
      previews/000000.png 8-bit tone-mapped quick look (for people; solvers read images/)
      README.md           the dataset card (Hugging Face front matter, config, counts, columns)
      labels/000000.json  the sample's full label, written last: its presence marks a finished
                          sample
      sha256sums.txt      SHA-256 of every file above but dataset.json (cornersim.dataset.manifest)
"""

from __future__ import annotations

from pathlib import Path

IMAGES = "images"
LINEAR = "linear"
LABELS = "labels"
PREVIEWS = "previews"
CARD = "README.md"
DATASET_JSON = "dataset.json"
CONFIG_JSON = "config.json"
METADATA_JSONL = "metadata.jsonl"
LABELS_PARQUET = "labels.parquet"


def stem(index: int) -> str:
    """File stem of sample ``index`` (zero-padded to six digits)."""
    return f"{index:06d}"


def image_suffix(dtype: object) -> str:
    """File suffix of a sensor image: PNG for integer DN, TIFF for float32 (noise-free)."""
    import numpy as np

    return ".tif" if np.dtype(dtype).kind == "f" else ".png"


def image_name(index: int, suffix: str = ".png") -> str:
    """Path of sample ``index``'s sensor image relative to the dataset folder."""
    return f"{IMAGES}/{stem(index)}{suffix}"


def linear_path(root: Path, index: int) -> Path:
    """Irradiance EXR of sample ``index``."""
    return root / LINEAR / f"{stem(index)}.exr"


def label_path(root: Path, index: int) -> Path:
    """Label JSON of sample ``index``; it exists only once the sample is complete."""
    return root / LABELS / f"{stem(index)}.json"


def preview_path(root: Path, index: int) -> Path:
    """8-bit quick-look PNG of sample ``index``."""
    return root / PREVIEWS / f"{stem(index)}.png"


def linear_name(index: int) -> str:
    """Path of sample ``index``'s irradiance EXR relative to the dataset folder."""
    return f"{LINEAR}/{stem(index)}.exr"


def label_name(index: int) -> str:
    """Path of sample ``index``'s label relative to the dataset folder."""
    return f"{LABELS}/{stem(index)}.json"

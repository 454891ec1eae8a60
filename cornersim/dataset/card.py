"""The dataset card: ``README.md`` in the dataset folder, as Hugging Face reads it.

The card opens with YAML front matter (``license``, ``pretty_name``, ``size_categories``,
``tags``, a ``configs`` entry naming the images and ``metadata.jsonl``, and
``dataset_info.features`` with a type for every column, so ``datasets.load_dataset(DIR)`` gives
typed columns, nulls included), then says in words what the folder holds: counts, image format,
columns with their types, and the config. It holds no timings or host facts (those live in
``dataset.json``), so the same config gives the same card.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from cornersim.atomic import write_text_atomic
from cornersim.dataset import layout
from cornersim.dataset.config import setting
from cornersim.io import json_text

#: Hugging Face ``size_categories`` bounds: (upper bound exclusive, tag).
SIZE_CATEGORIES = ((1_000, "n<1K"), (10_000, "1K<n<10K"), (100_000, "10K<n<100K"),
                   (1_000_000, "100K<n<1M"), (10_000_000, "1M<n<10M"))


def size_category(n: int) -> str:
    """Hugging Face's ``size_categories`` tag of ``n`` samples."""
    for bound, tag in SIZE_CATEGORIES:
        if n < bound:
            return tag
    return "n>10M"


def hf_dtype(arrow_type: Any) -> Any:
    """A Hugging Face feature (YAML form) of an Arrow type."""
    import pyarrow as pa

    if pa.types.is_fixed_size_list(arrow_type):
        return {"list": hf_dtype(arrow_type.value_type), "length": arrow_type.list_size}
    if pa.types.is_list(arrow_type) or pa.types.is_large_list(arrow_type):
        return {"list": hf_dtype(arrow_type.value_type)}
    if pa.types.is_string(arrow_type) or pa.types.is_large_string(arrow_type):
        return "string"
    if pa.types.is_boolean(arrow_type):
        return "bool"
    return str(arrow_type).replace("double", "float64")


def _yaml_feature(name: str, dtype: Any, indent: str) -> list[str]:
    """One entry of ``dataset_info.features`` in the YAML form ``datasets`` writes."""
    lines = [f"{indent}- name: {name}"]
    if isinstance(dtype, str):
        return [*lines, f"{indent}  dtype: {dtype}"]
    return lines + _yaml_list(dtype, indent + "  ")


def _yaml_list(dtype: dict[str, Any], pad: str) -> list[str]:
    inner = dtype["list"]
    lines = [f"{pad}list: {inner}"] if isinstance(inner, str) else \
        [f"{pad}list:", *_yaml_list(inner, pad + "  ")]
    if "length" in dtype:
        lines.append(f"{pad}length: {dtype['length']}")
    return lines


def card_text(root: Path, config: dict[str, Any], n: int) -> str:
    """The card of the dataset in ``root`` (its ``labels.parquet`` must exist)."""
    import pyarrow.parquet as pq

    table = pq.read_table(root / layout.LABELS_PARQUET,
                          columns=["sample_image", "sensor_dtype", "sensor_parameters_bits",
                                   "sensor_max_dn"]).to_pydict()
    schema = pq.read_schema(root / layout.LABELS_PARQUET)
    first = json.loads(layout.label_path(root, 0).read_text())
    suffixes = sorted({Path(name).suffix for name in table["sample_image"]})
    suffix = "/".join(suffixes)
    licence = setting(config, "", "license") or "unknown"

    def values(column: str) -> str:  # one value, or every value a sensor nuisance gave
        return " or ".join(str(v) for v in sorted(set(table[column])))

    yaml = ["---", f"license: {licence}", f"pretty_name: {json.dumps(config['name'])}",
            "size_categories:", f"- {size_category(n)}",
            "tags:", "- synthetic", "- cube-corner", "- pose-estimation", "- cornersim",
            "configs:", "- config_name: default", "  data_files:", "  - split: train",
            "    path:", *(f"    - {layout.IMAGES}/*{x}" for x in suffixes),
            f"    - {layout.METADATA_JSONL}",
            "dataset_info:", "  features:", "  - name: image", "    dtype: image"]
    for field in schema:
        yaml += _yaml_feature(field.name, hf_dtype(field.type), "  ")
    yaml += ["---", ""]
    columns = "\n".join(f"| `{f.name}` | {_type_words(hf_dtype(f.type))} |" for f in schema)
    body = f"""# {config['name']}

{config['description'] or 'A cornersim dataset.'}

Synthetic images of the light a cube-corner retroreflector returns, made by `cornersim
generate`, with every sample's orientation as its label.

- **Samples:** {n}, one split (`train`)
- **Images:** `{layout.IMAGES}/NNNNNN{suffix}`, {first['width']} x {first['height']} px at \
{first['pixel_mm']} mm per pixel in object space; {values('sensor_dtype')} digital numbers, \
{values('sensor_parameters_bits')} significant bits (0 to {values('sensor_max_dn')} DN; a PNG \
of fewer bits than its depth carries an `sBIT` chunk)
- **Irradiance:** `{layout.LINEAR}/NNNNNN.exr`, float32, 1.0 = the whole beam returned losslessly
- **Previews:** `{layout.PREVIEWS}/NNNNNN.png`, 8-bit tone-mapped quick looks (not for solvers)
- **Labels:** `{layout.LABELS}/NNNNNN.json` (full), `{layout.METADATA_JSONL}` (Hugging Face
  imagefolder) and `{layout.LABELS_PARQUET}` (the same columns, typed)
- **Orientation:** `R` (body to world, 3 x 3), `qw, qx, qy, qz` (the same rotation as a unit
  quaternion, scalar first, `qw >= 0`), `angles_deg_phi/theta/gamma` (degrees,
  `R = Rz(phi) Ry(theta) Rz(gamma - phi)`; see docs/conventions.md)
- **Licence:** {licence}
- **Seed:** {config['seed']} (the same config and seed give the same bytes)

Load it with `pandas.read_parquet("{layout.LABELS_PARQUET}")` (every column typed), or with
Hugging Face `datasets`. The `imagefolder` loader infers types from `{layout.METADATA_JSONL}`,
where a column that is null in every row (`glass` without a named glass, say) comes back as type
`null`; the card's `dataset_info.features` types every column, so pass them:

```python
import datasets
from datasets.info import DatasetInfosDict
from huggingface_hub import DatasetCard

card = DatasetCard.load("DIR/README.md")
features = DatasetInfosDict.from_dataset_card_data(card.data)["default"].features
ds = datasets.load_dataset("DIR", split="train", features=features)
```

## Columns

Units are in the names (`_mm`, `_deg`, `_px`, `_nm`, `_s`, `_e`, `_dn`).

| column | type |
| --- | --- |
{columns}

## Config

```json
{json_text(config).rstrip()}
```
"""
    return "\n".join(yaml) + body


def write_card(root: Path, config: dict[str, Any], n: int) -> None:
    """Write ``root/README.md`` (:func:`card_text`) atomically."""
    write_text_atomic(root / layout.CARD, card_text(root, config, n))


def _type_words(dtype: Any) -> str:
    if isinstance(dtype, str):
        return dtype
    inner = _type_words(dtype["list"])
    return f"list of {dtype['length']} {inner}" if "length" in dtype else f"list of {inner}"

"""The export's tables as Parquet files (``jpal export --format parquet``; pyarrow is the optional
``parquet`` extra).

Each file's Arrow schema is made from the same ``Column`` definitions as the CSV header, the
codebook and the bundle's Table Schema: integer -> int64, number -> float64, boolean -> bool,
string -> string, datetime -> timestamp[us, UTC], json -> string (the JSON text, keys sorted).
Every field carries its description, unit and allowed values as metadata, and the file carries
the Frictionless Table Schema of its CSV twin, so both describe the same table. Rows are written
in batches, as the CSV export streams them.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

from sqlalchemy.orm import Session, sessionmaker

from app.errors import Unavailable
from app.services.data import bundle, export
from app.services.data.columns import Column

if TYPE_CHECKING:
    import pandas as pd

Factory = sessionmaker[Session]
ROWS_PER_BATCH = 500
SCHEMA_KEY = b"frictionless:schema"
INSTALL_HINT = "pip install 'jpal-ha-lab[parquet]'"


class ParquetUnavailable(Unavailable):
    """pyarrow, which writes Parquet, is not installed."""


def _pyarrow() -> tuple[ModuleType, ModuleType]:
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError:
        raise ParquetUnavailable(f"Parquet tables need pyarrow, which is not installed: {INSTALL_HINT}") from None
    return pyarrow, pyarrow.parquet


def _arrow_type(pa: ModuleType, kind: str) -> Any:
    return {
        "integer": pa.int64(),
        "number": pa.float64(),
        "boolean": pa.bool_(),
        "string": pa.string(),
        "datetime": pa.timestamp("us", tz="UTC"),
        "json": pa.string(),
    }[kind]


def arrow_schema(columns: Sequence[Column]) -> Any:
    """The Arrow schema of one table: a field per column, its codebook text as metadata."""
    pa, _parquet = _pyarrow()
    fields = []
    for column in columns:
        metadata = {"description": column.described(), "type": column.type}
        if column.unit:
            metadata["unit"] = column.unit
        if column.values:
            metadata["enum"] = json.dumps(list(column.values))
        fields.append(pa.field(column.name, _arrow_type(pa, column.type), nullable=True, metadata=metadata))
    table_schema = json.dumps(bundle.table_schema(columns), ensure_ascii=False)
    return pa.schema(fields, metadata={SCHEMA_KEY: table_schema.encode()})


# ---- values -----------------------------------------------------------------------------------


def _integer(value: Any) -> int:
    return int(value)


def _number(value: Any) -> float | None:
    number = float(value)
    return number if math.isfinite(number) else None  # as the CSV: an empty cell


def _datetime(value: Any) -> datetime:
    moment = value if isinstance(value, datetime) else datetime.fromisoformat(str(value))
    return moment.replace(tzinfo=UTC) if moment.tzinfo is None else moment.astimezone(UTC)


def _json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, ensure_ascii=False)


def _string(value: Any) -> str | None:
    return str(value) or None  # as the CSV (and its Table Schema): an empty text is a missing value


CONVERTERS: dict[str, Callable[[Any], Any]] = {
    "integer": _integer,
    "number": _number,
    "boolean": bool,
    "string": _string,
    "datetime": _datetime,
    "json": _json,
}


def _batch(pa: ModuleType, schema: Any, columns: Sequence[Column], records: Sequence[Mapping[str, Any]]) -> Any:
    arrays = []
    for column in columns:
        convert = CONVERTERS[column.type]
        values = [None if (v := record.get(column.name)) is None else convert(v) for record in records]
        arrays.append(pa.array(values, type=_arrow_type(pa, column.type)))
    return pa.Table.from_arrays(arrays, schema=schema)


# ---- writing ----------------------------------------------------------------------------------


def write_parquet(path: Path, columns: Sequence[Column], records: Iterable[Mapping[str, Any]]) -> int:
    """Write one table to ``path`` (owner-only, as the CSV export); return its number of rows."""
    pa, parquet = _pyarrow()
    schema = arrow_schema(columns)
    descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    os.fchmod(descriptor, 0o600)
    count = 0
    with os.fdopen(descriptor, "wb") as handle, parquet.ParquetWriter(handle, schema) as writer:
        batch: list[Mapping[str, Any]] = []
        for record in records:
            batch.append(record)
            if len(batch) == ROWS_PER_BATCH:
                writer.write_table(_batch(pa, schema, columns, batch))
                count, batch = count + len(batch), []
        if batch or count == 0:
            writer.write_table(_batch(pa, schema, columns, batch))
            count += len(batch)
    return count


def export_parquet(
    factory: Factory, out_dir: Path, study_id: int | None = None, quality_overrides: Mapping[str, float] | None = None
) -> dict[str, int]:
    """Every table of the export (codebook included) as NAME.parquet in ``out_dir``; the number
    of rows of each."""
    _pyarrow()  # the one-line error before anything is written
    if study_id is not None:
        export.study_label(factory, study_id)
    out_dir.mkdir(parents=True, exist_ok=True, mode=0o700)
    counts = {}
    for name, (columns, source) in export.export_files(factory, study_id, quality_overrides).items():
        parquet_name = name.removesuffix(".csv") + ".parquet"
        counts[parquet_name] = write_parquet(out_dir / parquet_name, columns, source())
    return counts


# ---- reading back -----------------------------------------------------------------------------


def load_parquet(directory: Path | str) -> dict[str, pd.DataFrame]:
    """Every NAME.parquet of ``directory`` as a DataFrame with the dtypes ``bundle.load_bundle``
    gives (Int64, Float64, boolean, string, datetime64[us, UTC]; json columns parsed)."""
    import pandas as pd

    _pyarrow()
    frames = {}
    for path in sorted(Path(directory).glob("*.parquet")):
        frame = pd.read_parquet(path, dtype_backend="numpy_nullable")
        kinds = {field["name"]: field["type"] for field in _table_schema(path)["fields"]}
        for name, kind in kinds.items():
            if kind == "object":  # the Table Schema's name of a json column
                frame[name] = [None if pd.isna(v) else json.loads(v) for v in frame[name]]
            elif kind == "string":  # pandas' default string storage, as load_bundle's
                frame[name] = frame[name].astype("string")
        frames[path.stem] = frame
    return frames


def _table_schema(path: Path) -> dict[str, Any]:
    _pa, parquet = _pyarrow()
    metadata = parquet.read_schema(path).metadata or {}
    return dict(json.loads(metadata[SCHEMA_KEY]))

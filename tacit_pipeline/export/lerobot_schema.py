"""The Arrow columns of LeRobot v3 data files, as Hugging Face ``datasets`` types them.

The files are those LeRobot's own writer produces, so that its tools (``lerobot-edit-dataset``)
can edit them: N-D features carry Hugging Face ``datasets``' ArrayND extension type (Arrow field
metadata, ``array_extension``; ``datasets`` itself is not needed). ``data_schema`` and
``arrow_column`` write the columns (``lerobot``), ``column_array`` reads them back
(``lerobot_import``), in either layout of N-D features.
"""
from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

ARROW_TYPES = {"float32": pa.float32(), "float64": pa.float64(), "int64": pa.int64(), "uint16": pa.uint16(),
               "uint8": pa.uint8(), "bool": pa.bool_()}
# Hugging Face datasets' extension types of N-D features (Array2D ... Array5D), as Arrow field metadata
ARRAY_EXTENSION = "datasets.features.features.Array{ndim}DExtensionType"
MAX_ARRAY_DIMS = 5
EXTENSION_NAME_KEY = b"ARROW:extension:name"
EXTENSION_METADATA_KEY = b"ARROW:extension:metadata"


def storage_type(ft: dict) -> pa.DataType:
    """The Arrow type of one feature's column as Hugging Face ``datasets`` stores it: a scalar for
    shape (1,), a fixed-size list for 1-D shapes, and for N-D shapes lists of lists (variable-size,
    the storage of ``datasets``' ArrayND extension types)."""
    shape, typ = list(ft["shape"]), ARROW_TYPES[ft["dtype"]]
    if shape == [1]:
        return typ
    if len(shape) == 1:
        return pa.list_(typ, int(shape[0]))
    for _ in shape:
        typ = pa.list_(typ)
    return typ


def array_extension(ft: dict) -> dict[bytes, bytes] | None:
    """The Arrow field metadata that makes an N-D column the ``datasets`` extension type
    ``Array<N>DExtensionType`` (N = 2..5) its writer produces: the extension name, and as extension
    metadata ``datasets``' serialisation, the JSON ``[shape, dtype]``; None for scalar and 1-D features.
    pyarrow writes these keys into the parquet file's Arrow schema, so a reader that has the type
    registered (``import datasets``) reads the column as that type, one without it as the plain lists."""
    shape = [int(n) for n in ft["shape"]]
    if len(shape) < 2:
        return None
    return {EXTENSION_NAME_KEY: ARRAY_EXTENSION.format(ndim=len(shape)).encode(),
            EXTENSION_METADATA_KEY: json.dumps([shape, ft["dtype"]]).encode()}


def arrow_column(values: np.ndarray, shape: list[int], dtype: str) -> pa.Array:
    """(T, *shape) values as the storage array of their column (``storage_type``)."""
    values = np.ascontiguousarray(np.asarray(values))
    arr = pa.array(values.reshape(-1), type=ARROW_TYPES[dtype])
    if list(shape) == [1]:
        return arr
    if len(shape) == 1:
        return pa.FixedSizeListArray.from_arrays(arr, int(shape[0]))
    for n in reversed(shape):
        count = len(arr) // n
        arr = pa.ListArray.from_arrays(pa.array(np.arange(0, count * n + 1, n, dtype=np.int32)), arr)
    return arr


def hf_feature(ft: dict) -> dict:
    """The Hugging Face ``datasets`` (4.x, which LeRobot 0.4 requires) feature of one LeRobot feature,
    as ``datasets`` writes it into the schema's ``huggingface`` metadata: ``Value``, ``List`` with a
    length for 1-D shapes, ``Array<N>D`` for N-D shapes."""
    shape, dtype = [int(n) for n in ft["shape"]], ft["dtype"]
    if shape == [1]:
        return {"dtype": dtype, "_type": "Value"}
    if len(shape) == 1:
        return {"feature": {"dtype": dtype, "_type": "Value"}, "length": shape[0], "_type": "List"}
    return {"shape": shape, "dtype": dtype, "_type": f"Array{len(shape)}D"}


def data_schema(features: dict[str, dict]) -> pa.Schema:
    """The schema of the data files: one field per non-video feature (``storage_type``, N-D fields
    with their ``array_extension`` metadata) and ``datasets``' ``huggingface`` schema metadata."""
    cols = {k: ft for k, ft in features.items() if ft["dtype"] != "video"}
    fields = [pa.field(key, storage_type(ft), metadata=array_extension(ft)) for key, ft in cols.items()]
    hf = {"info": {"features": {k: hf_feature(ft) for k, ft in cols.items()}}}
    return pa.schema(fields, metadata={"huggingface": json.dumps(hf)})


def column_array(col: pa.ChunkedArray | pa.Array) -> tuple[np.ndarray | None, str]:
    """(T, *dims) values of a scalar, fixed-size-list or nested-list column; (None, why) when its rows are
    ragged or null. Both layouts of N-D features read the same: plain nested lists (our exports before
    the ArrayND types), and ``datasets``' ArrayND columns, whose storage is those lists (read as the
    lists where the extension type is not registered, as the type, unwrapped here, where it is)."""
    arr = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
    if isinstance(arr.type, pa.BaseExtensionType):
        arr = arr.storage
    T = len(arr)
    dims = []
    while pa.types.is_list(arr.type) or pa.types.is_fixed_size_list(arr.type) or pa.types.is_large_list(arr.type):
        if arr.null_count:
            return None, f"{arr.null_count} null rows"
        lengths = pc.list_value_length(arr)
        lo, hi = (pc.min(lengths).as_py(), pc.max(lengths).as_py()) if len(arr) else (0, 0)
        if lo != hi:
            return None, f"rows of {lo} to {hi} values (ragged)"
        dims.append(int(lo))
        arr = arr.flatten()
    if arr.null_count:
        return None, f"{arr.null_count} null values"
    return arr.to_numpy(zero_copy_only=False).reshape((T, *dims)), ""


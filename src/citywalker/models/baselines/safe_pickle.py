"""Read a `torch.save` zip file without running any of its pickled code: tensors are rebuilt, every class is inert.

The released GNM and ViNT checkpoints pickle whole `nn.Module`s (the reference's classes, efficientnet-pytorch's,
torch's), optimisers and schedulers. Unpickling them normally imports those modules and runs their
`__setstate__`; a hostile file can run anything. Here the pickle's globals resolve to our objects only:

- torch's tensor rebuilders (`torch._utils._rebuild_tensor_v2`, `_rebuild_parameter`, …), storage types and
  dtypes → our own functions that build tensors from the file's storages;
- a few builtins that only hold data (`set`, `frozenset`, `dict`, `list`, `tuple`, `slice`, …) and
  `collections.OrderedDict` / `defaultdict` (as a plain dict);
- every other class or function name (`vint_train.models.vint.vint.ViNT`, `torch.nn.modules.linear.Linear`,
  `efficientnet_pytorch.utils.GlobalParams`, …) → an `Inert` stand-in named after it: "constructing" one only
  records its arguments, and its state is stored as plain attributes by our own `__setstate__`. Nothing of the
  named module is imported, no constructor, `__setstate__` or `__reduce__` of theirs is run.

A global that no checkpoint needs and that a hostile file would use — `os.*`, `posix.*`, `subprocess.*`,
`builtins.eval` / `exec` / `getattr` / `__import__`, `sys.*`, `importlib.*`, torch names outside the tensor
rebuilders, `torch.nn`, `torch.optim` and `torch._C._nn` (activations), … — is refused with `UnsafePickleError`
naming it, before anything is built.

`inert_state_dict(obj)` walks an inert `nn.Module` tree (its `_parameters`, `_buffers`, `_modules`) into the
state dict `module.state_dict()` would have given.
"""

from __future__ import annotations

import _compat_pickle
import pickle
import zipfile
from collections import OrderedDict
from pathlib import Path
from typing import Any

import torch

from citywalker.errors import CitywalkerError

DATA_BUILTINS = {
    "set",
    "frozenset",
    "dict",
    "list",
    "tuple",
    "slice",
    "complex",
    "bytearray",
    "bytes",
    "str",
    "int",
    "float",
    "bool",
    "object",
    "range",
}
REFUSED_ROOTS = set(
    [
        "os",
        "posix",
        "nt",
        "subprocess",
        "sys",
        "shutil",
        "socket",
        "importlib",
        "runpy",
        "pickle",
        "_pickle",
        "marshal",
        "ctypes",
        "code",
        "codeop",
        "pty",
        "io",
        "_io",
        "tempfile",
        "pathlib",
        "webbrowser",
        "multiprocessing",
        "threading",
        "_thread",
        "signal",
        "functools",
        "operator",
        "types",
        "inspect",
        "codecs",
        "pydoc",
        "timeit",
        "asyncio",
        "platform",
        "glob",
        "urllib",
        "http",
        "ftplib",
        "smtplib",
        "telnetlib",
        "requests",
        "setuptools",
        "pip",
        "distutils",
        "site",
        "builtins",
        "__builtin__",
        "copy",
        "gc",
        "weakref",
        "zipimport",
        "pkgutil",
        "ensurepip",
        "venv",
        "sysconfig",
    ]
)


class UnsafePickleError(CitywalkerError, ValueError):
    """A pickle that names a global no checkpoint needs (the message names it); nothing from it was run."""


class NotATorchFileError(CitywalkerError, ValueError):
    """Bytes that are not a `torch.save` zip archive."""


class Inert:
    """Stand-in for a class named in a pickle: holds the arguments it was "built" with and its state as
    attributes. `ref_name` (class attribute) is the dotted name the pickle gave."""

    ref_name = "?"

    def __new__(cls, *args, **kwargs):
        obj = object.__new__(cls)
        obj.__dict__["_args"] = args
        return obj

    def __init__(self, *args, **kwargs):
        pass

    def __setstate__(self, state):
        slots = None
        if isinstance(state, tuple) and len(state) == 2:
            state, slots = state
        for part in (state, slots):
            if isinstance(part, dict):
                self.__dict__.update({str(k): v for k, v in part.items()})
            elif part is not None:
                self.__dict__["_state"] = part

    def __repr__(self) -> str:
        return f"<inert {self.ref_name}>"


class _StorageType:
    """A pickled storage class (`torch.FloatStorage`, `torch.UntypedStorage`, …): its element dtype."""

    def __init__(self, dtype: torch.dtype):
        self.dtype = dtype


def _rebuild_tensor_v2(storage, storage_offset, size, stride, requires_grad=False, backward_hooks=None, metadata=None):
    if not isinstance(storage, torch.Tensor):
        raise UnsafePickleError("a tensor whose storage is not one of the file's storages")
    if len(size) == 0:
        return storage[storage_offset].clone()
    return torch.as_strided(storage, tuple(size), tuple(stride), int(storage_offset))


def _rebuild_tensor(storage, storage_offset, size, stride):
    return _rebuild_tensor_v2(storage, storage_offset, size, stride)


def _rebuild_parameter(data, requires_grad=False, backward_hooks=None, *state):
    return data


def _rebuild_from_type_v2(func, new_type, args, state):
    if func not in (_rebuild_tensor_v2, _rebuild_tensor, _rebuild_parameter):
        raise UnsafePickleError(
            f"a tensor rebuilt by {getattr(func, 'ref_name', func)!r}, which is not a tensor rebuilder"
        )
    return func(*args)


def _plain_dict(*args):
    """`collections.defaultdict(factory)` as a plain dict (its factory is never called)."""
    return {}


TORCH_REBUILDERS = {
    "torch._utils._rebuild_tensor_v2": _rebuild_tensor_v2,
    "torch._utils._rebuild_tensor": _rebuild_tensor,
    "torch._utils._rebuild_parameter": _rebuild_parameter,
    "torch._utils._rebuild_parameter_with_state": _rebuild_parameter,
    "torch._tensor._rebuild_from_type_v2": _rebuild_from_type_v2,
}
STORAGE_DTYPES = {
    "DoubleStorage": torch.float64, "FloatStorage": torch.float32, "HalfStorage": torch.float16,
    "BFloat16Storage": torch.bfloat16, "LongStorage": torch.int64, "IntStorage": torch.int32,
    "ShortStorage": torch.int16, "CharStorage": torch.int8, "ByteStorage": torch.uint8, "BoolStorage": torch.bool,
    "UntypedStorage": torch.uint8,
}  # fmt: skip


# torch modules whose classes and functions pickled modules refer to (layers, activations such as
# `torch._C._nn.gelu`, optimisers, schedulers); they stay inert like any other name
TORCH_DATA_MODULES = ("torch.nn.", "torch.optim.", "torch._C._nn")


class _Unpickler(pickle.Unpickler):
    def __init__(self, file, archive: zipfile.ZipFile, prefix: str, source: str):
        super().__init__(file)
        self.archive, self.prefix, self.source = archive, prefix, source
        self.storages: dict[str, torch.Tensor] = {}
        self.inert: dict[str, type] = {}

    def find_class(self, module: str, name: str) -> Any:
        # protocol-2 pickles spell some names as Python 2 did (`commands.Popen` is subprocess.Popen,
        # `__builtin__.eval` builtins.eval): judge the Python 3 name, as unpickling would resolve it
        if (module, name) in _compat_pickle.NAME_MAPPING:
            module, name = _compat_pickle.NAME_MAPPING[(module, name)]
        module = _compat_pickle.IMPORT_MAPPING.get(module, module)
        full = f"{module}.{name}"
        root = module.split(".")[0]
        if root in ("builtins", "__builtin__") and name in DATA_BUILTINS:
            return {"set": set, "frozenset": frozenset, "dict": dict, "list": list, "tuple": tuple, "slice": slice,
                    "complex": complex, "bytearray": bytearray, "bytes": bytes, "str": str, "int": int,
                    "float": float, "bool": bool, "object": object, "range": range}[name]  # fmt: skip
        if full == "collections.OrderedDict":
            return OrderedDict
        if full == "collections.defaultdict":
            return _plain_dict
        if full in TORCH_REBUILDERS:
            return TORCH_REBUILDERS[full]
        if module in ("torch", "torch.storage") and name in STORAGE_DTYPES:
            return _StorageType(STORAGE_DTYPES[name])
        if module == "torch" and isinstance(getattr(torch, name, None), torch.dtype):
            return getattr(torch, name)
        if full in ("torch.Size", "torch.device"):
            return tuple if name == "Size" else str
        if full in ("copyreg._reconstructor", "copy_reg._reconstructor"):
            return lambda cls, base, state: (
                cls.__new__(cls) if isinstance(cls, type) and issubclass(cls, Inert) else self._refuse(full)
            )
        if root in REFUSED_ROOTS or (root == "torch" and not module.startswith(TORCH_DATA_MODULES)):
            self._refuse(full)
        if full not in self.inert:
            self.inert[full] = type(name, (Inert,), {"ref_name": full, "__module__": "citywalker.inert"})
        return self.inert[full]

    def _refuse(self, full: str):
        raise UnsafePickleError(
            f"{self.source}: refused: its pickle names the global {full}, which a checkpoint never needs; nothing "
            "from it was run"
        )

    def persistent_load(self, pid):
        if not (isinstance(pid, tuple) and len(pid) == 5 and pid[0] == "storage" and isinstance(pid[1], _StorageType)):
            raise UnsafePickleError(f"{self.source}: an unknown persistent reference {str(pid)[:80]}")
        _, kind, key, _location, _numel = pid
        key = str(key)
        if key not in self.storages:
            try:
                raw = self.archive.read(f"{self.prefix}data/{key}")
            except KeyError:
                raise NotATorchFileError(f"{self.source}: storage {key} is missing from the archive") from None
            self.storages[key] = (
                torch.frombuffer(bytearray(raw), dtype=kind.dtype) if raw else torch.empty(0, dtype=kind.dtype)
            )
        return self.storages[key]


def load_inert(path: str | Path) -> Any:
    """The object a `torch.save` zip file holds, tensors rebuilt and every class inert (see the module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise NotATorchFileError(f"{path}: no such file")
    if not zipfile.is_zipfile(path):
        raise NotATorchFileError(
            f"{path}: not a torch.save zip archive (the format of torch ≥ 1.6; re-save older files with a newer torch)"
        )
    with zipfile.ZipFile(path) as archive:
        pkl = [n for n in archive.namelist() if n.endswith("data.pkl") and n.count("/") == 1]
        if len(pkl) != 1:
            raise NotATorchFileError(f"{path}: a zip archive without one <name>/data.pkl: not a torch.save file")
        prefix = pkl[0][: -len("data.pkl")]
        with archive.open(pkl[0]) as f:
            try:
                return _Unpickler(f, archive, prefix, str(path)).load()
            except CitywalkerError:
                raise
            except Exception as e:  # malformed bytes: the unpickler ran nothing of theirs whatever it raised
                raise NotATorchFileError(f"{path}: unreadable pickle ({type(e).__name__}: {str(e)[:160]})") from None


def is_inert_module(obj: Any) -> bool:
    """An inert stand-in of an `nn.Module` (it has the module's `_parameters` and `_modules` tables)."""
    return (
        isinstance(obj, Inert)
        and isinstance(obj.__dict__.get("_parameters"), dict)
        and isinstance(obj.__dict__.get("_modules"), dict)
    )


def inert_state_dict(module: Inert, prefix: str = "") -> dict[str, torch.Tensor]:
    """What `state_dict()` of the pickled module would give: parameters and persistent buffers by dotted name."""
    out: dict[str, torch.Tensor] = {}
    d = module.__dict__
    skip = set(d.get("_non_persistent_buffers_set") or ())
    for table, drop in (("_parameters", set()), ("_buffers", skip)):
        for k, v in (d.get(table) or {}).items():
            if isinstance(v, torch.Tensor) and k not in drop:
                out[prefix + k] = v
    for k, sub in (d.get("_modules") or {}).items():
        if sub is not None and is_inert_module(sub):
            out.update(inert_state_dict(sub, f"{prefix}{k}."))
    return out

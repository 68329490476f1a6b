"""Electronic data sheets (CiA 306 INI, configs/eds/*.eds) read with canopen's import_od.

The rig takes from an EDS only what the standard defines (an object's index, data type,
access, default value and whether it can be mapped), so a vendor's EDS replaces ours
without code changes. Every problem is one ConfigError naming the file and the object:
a file that is missing, not an INI data sheet, or lacks an object the configuration
writes or maps.
"""
from __future__ import annotations

import configparser
import functools
import logging
import os
import warnings
from pathlib import Path

import canopen
from canopen.objectdictionary import ODArray, ODRecord, ODVariable

from plant.config import ConfigError

__all__ = ["Eds", "load_eds", "object_label"]


def object_label(index: int, subindex: int = 0) -> str:
    return f"0x{index:04X}:{subindex:02X}" if subindex else f"0x{index:04X}"


class Eds:
    """One drive's object dictionary from its EDS, for node ``node_id`` ($NODEID resolved)."""

    def __init__(self, path: str, node_id: int, od):
        self.path, self.node_id, self.od = path, node_id, od
        info = od.device_information
        self.product = info.product_name or Path(path).stem
        self.vendor_number = info.vendor_number
        self.product_number = info.product_number

    def __repr__(self) -> str:
        return f"Eds({self.path!r}, node {self.node_id}, {len(self.od)} objects)"

    def variable(self, index: int, subindex: int = 0) -> ODVariable | None:
        """The object (index, subindex), or None when the EDS has no such object."""
        obj = self.od.get(index)
        if isinstance(obj, (ODRecord, ODArray)):
            return obj.subindices.get(subindex)
        if isinstance(obj, ODVariable) and subindex == 0:
            return obj
        return None

    def require(self, index: int, subindex: int, why: str) -> ODVariable:
        """The object, or a ConfigError naming the file, the object and why it is needed."""
        var = self.variable(index, subindex)
        if var is None:
            raise ConfigError(f"object {object_label(index, subindex)} missing ({why})", self.path)
        if var.data_type is None:
            raise ConfigError(f"object {object_label(index, subindex)} has no DataType", self.path)
        return var

    def default(self, index: int, subindex: int = 0):
        var = self.variable(index, subindex)
        if var is None:
            return None
        return var.value if var.value is not None else var.default

    def fresh_od(self):
        """A new object dictionary of the same file (a simulated drive owns its own)."""
        return _import(self.path, self.node_id)


def _import(path: str, node_id: int):
    logger = logging.getLogger("canopen.objectdictionary.eds")
    level = logger.level
    logger.setLevel(logging.ERROR)          # its warnings would go to the operator's console
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)   # (its logger.warn)
            return canopen.import_od(path, node_id)
    except FileNotFoundError:
        raise ConfigError("file not found", path) from None
    except IsADirectoryError:
        raise ConfigError("is a directory, not an EDS file", path) from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"not an EDS (CiA 306 INI text): not text ({exc.reason})", path) from None
    except configparser.Error as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"not an EDS (CiA 306 INI): {first}", path) from None
    except ValueError as exc:
        raise ConfigError(f"not an EDS: {' '.join(str(exc).split())}", path) from None
    except (KeyError, IndexError, TypeError, AttributeError) as exc:
        raise ConfigError(f"not an EDS (CiA 306): malformed section or entry ({exc!r})",
                          path) from None
    except OSError as exc:
        raise ConfigError(f"cannot read: {exc.strerror or exc}", path) from None
    finally:
        logger.setLevel(level)


@functools.lru_cache(maxsize=32)
def _load(path: str, mtime: float, node_id: int) -> Eds:
    od = _import(path, node_id)
    if not len(od):
        raise ConfigError("not an EDS (CiA 306): no object sections ([1000], [6041], ...)", path)
    return Eds(path, node_id, od)


def load_eds(path: str | Path, node_id: int) -> Eds:
    """The EDS at ``path`` for node ``node_id`` (cached per file and node)."""
    path = str(path)
    try:
        mtime = os.stat(path).st_mtime
    except FileNotFoundError:
        raise ConfigError("file not found", path) from None
    except OSError as exc:
        raise ConfigError(f"cannot read: {exc.strerror or exc}", path) from None
    return _load(path, mtime, node_id)

"""Storm and PRISM interoperability (docs/storm.md).

The export (`export`): a spec's world with its safety rules made visible, as Storm's explicit
format (DRN) or a PRISM MDP, with the properties file that states what the shield guarantees.
The cross-check (`storm`): Storm reads the export and its answers are compared with the tables
state by state. stormpy is optional (`pip install 'shieldlang[storm]'`) and imported only by
the cross-check.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from shieldlang._lazy import lazy_exports

if TYPE_CHECKING:
    from shieldlang.interop.export import ExportedModel, export_model, spec_model, write_files
    from shieldlang.interop.storm import StormReport, cross_check, cross_check_spec

__all__ = [
    "ExportedModel",
    "StormReport",
    "cross_check",
    "cross_check_spec",
    "export_model",
    "spec_model",
    "write_files",
]

__getattr__ = lazy_exports(
    __name__,
    {
        "ExportedModel": "export",
        "export_model": "export",
        "spec_model": "export",
        "write_files": "export",
        "StormReport": "storm",
        "cross_check": "storm",
        "cross_check_spec": "storm",
    },
)

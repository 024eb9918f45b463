"""Reading the real ArmPi FPV recordings vendored in ``recordings/`` (provenance and licence: its SOURCE.md, LICENSE).

The folder keeps the layout of the public repository sonic160/digital_twin_robot: one folder per recorded run with
six ``data_motor_k.csv`` files (k = bus-servo ID), a ``Test conditions*.xlsx`` per dataset folder describing its
runs, and the servo step tests under ``robot_digital_twin/condition_monitoring_python_ros/motor_position_test_data``.
"""

from __future__ import annotations

import functools
import re
import zipfile
from pathlib import Path
from xml.etree import ElementTree

from generators.armpi_fpv.recorded.csvrun import COLUMNS, UNLABELLED, VALID, read_run  # noqa: F401  (re-exported)

#: The vendored recordings (package data).
DEFAULT_SOURCE = Path(__file__).resolve().parent / "recordings"
_CM = "robot_digital_twin/condition_monitoring_matlab_ros/matlab_application/collected_data"
_P24 = "projects/maintenance_industry_4_2024/dataset"
#: The 2024 condition-monitoring runs. ``20240325_155003`` is taken in its labelled version (``training_data``, in
#: the repository's history only): its raw twin in ``collected_data`` has the same positions and voltages, and
#: keeping both would put one recording in a normal training fold and in the faulty test set.
DEFAULT_RUNS = tuple(
    [f"{_CM}/{r}" for r in (
        "20240105_164214", "20240105_165300", "20240105_165972", "20240320_152031", "20240320_153841",
        "20240320_155664", "20240321_122650", "20240325_135213", "20240325_152902", "20240425_093699",
        "20240425_094425", "20240426_140055", "20240426_141190", "20240426_141532", "20240426_141602",
        "20240426_141726", "20240426_141938", "20240426_141980", "20240503_163963", "20240503_164435",
        "20240503_164675", "20240503_165189")]
    + [f"{_P24}/training_data/20240325_155003"]
    + [f"{_P24}/additional_training_data_group_1/{r}" for r in (
        "20240529_122361", "20240529_122994", "20240529_123223", "20240529_123430", "20240529_124333",
        "20240529_125896", "20240529_130680", "20240529_131085", "20240529_131373", "20240529_131558",
        "20240529_131755", "20240529_132509", "20240529_133879")]
    + [f"{_P24}/additional_training_data_group_7/{r}" for r in (
        "20240604_101954", "20240604_102364", "20240604_102910", "20240604_103225", "20240604_103374",
        "20240604_103587", "20240604_103875", "20240604_104025", "20240604_104412", "20240604_104765")]
)
#: The normal runs among them: every label cell 0 (a test checks this list against the files), in recording order.
NORMAL_RUNS = tuple(DEFAULT_RUNS[i] for i in (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 13, 14, 15, 16, 17, 19, 23, 25, 27, 28,
                                               29, 30, 32, 34, 35, 37, 38))
STEP_DIR = "robot_digital_twin/condition_monitoring_python_ros/motor_position_test_data"


def description(folder: Path) -> str:
    """A run's description from the ``Test conditions*.xlsx`` beside its folder (empty when it is not listed)."""
    folder = Path(folder)
    return _folder_descriptions(folder.parent).get(folder.name, "")


@functools.cache
def _folder_descriptions(parent: Path) -> dict[str, str]:
    """Run name -> description from every ``*.xlsx`` of ``parent`` (columns ``Test id``, ``Description``)."""
    found: dict[str, str] = {}
    for path in sorted(parent.glob("*.xlsx")):
        for row in xlsx_rows(path)[1:]:
            if row.get("A", "").strip():
                found.setdefault(row["A"].strip(), row.get("B", "").strip())
    return found


_NS = "{http://schemas.openxmlformats.org/spreadsheetml/2006/main}"


def xlsx_rows(path: Path) -> list[dict[str, str]]:
    """The first sheet of an .xlsx workbook as rows of {column letter: cell text} (the standard library only).

    An .xlsx file is a zip of XML parts: text cells point into ``xl/sharedStrings.xml`` (``t="s"``) or hold
    their text inline (``t="inlineStr"``); other cells hold their value in ``<v>``.
    """
    with zipfile.ZipFile(path) as book:
        strings = []
        if "xl/sharedStrings.xml" in book.namelist():
            for item in ElementTree.fromstring(book.read("xl/sharedStrings.xml")).iter(f"{_NS}si"):
                strings.append("".join(t.text or "" for t in item.iter(f"{_NS}t")))
        sheet = ElementTree.fromstring(book.read("xl/worksheets/sheet1.xml"))
    rows = []
    for row in sheet.iter(f"{_NS}row"):
        cells = {}
        for cell in row.iter(f"{_NS}c"):
            column = re.match(r"[A-Z]+", cell.get("r", "")).group(0)
            value = cell.find(f"{_NS}v")
            if cell.get("t") == "s":
                cells[column] = strings[int(value.text)]
            elif cell.get("t") == "inlineStr":
                cells[column] = "".join(t.text or "" for t in cell.iter(f"{_NS}t"))
            elif value is not None:
                cells[column] = value.text or ""
        rows.append(cells)
    return rows


def activity(text: str) -> str:
    """``pick_and_place``, ``not_moving`` or ``other`` from a run description."""
    text = text.lower()
    if "pick up and place" in text:
        return "pick_and_place"
    if "not moving" in text:
        return "not_moving"
    return "other"

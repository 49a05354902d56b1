"""The one parser helper: every model loads as ``package://shelfpick/...``."""

from __future__ import annotations

from pathlib import Path

from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

MODELS_DIR = Path(__file__).resolve().parent
PACKAGE_XML = MODELS_DIR / "package.xml"


def package_uri(relative_path: str) -> str:
    """Returns ``package://shelfpick/<relative_path>``."""
    return f"package://shelfpick/{relative_path}"


def make_parser(plant: MultibodyPlant) -> Parser:
    """Returns a Parser for ``plant`` that knows the ``shelfpick`` package."""
    parser = Parser(plant)
    package_map = parser.package_map()
    if not package_map.Contains("shelfpick"):
        package_map.AddPackageXml(str(PACKAGE_XML))
    return parser

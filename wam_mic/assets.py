"""Where the bundled robot assets are, found without importing MuJoCo or Pinocchio."""

from __future__ import annotations

import os
import sysconfig
from pathlib import Path

ASSETS_ENV = "WAM_MIC_ASSETS"
"""Environment variable naming an ``assets`` directory that holds ``barrett_wam/wam.xml``."""

_WAM_XML = Path("barrett_wam") / "wam.xml"


def wam_xml_path() -> Path:
    """Path of the WAM's MJCF file ``assets/barrett_wam/wam.xml``.

    Looked up, in order: the repository's ``assets/`` beside the ``wam_mic`` package (a source
    checkout or an editable install); the directory named by ``$WAM_MIC_ASSETS``; and
    ``<data prefix>/share/wam_mic/assets`` (where a non-editable install would place the assets
    if the project ships them as setuptools data files).

    Raises:
        FileNotFoundError: none of these holds ``barrett_wam/wam.xml``; the message lists
            the places looked in.
    """
    candidates = [Path(__file__).resolve().parents[1] / "assets"]
    if os.environ.get(ASSETS_ENV):
        candidates.append(Path(os.environ[ASSETS_ENV]).expanduser())
    candidates.append(Path(sysconfig.get_path("data")) / "share" / "wam_mic" / "assets")
    for assets in candidates:
        if (assets / _WAM_XML).is_file():
            return assets / _WAM_XML
    looked = ", ".join(str(assets / _WAM_XML) for assets in candidates)
    raise FileNotFoundError(f"WAM asset not found; looked in: {looked} (set ${ASSETS_ENV})")

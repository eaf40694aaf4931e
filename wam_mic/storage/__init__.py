"""What wam_mic writes to disk: files written whole (:mod:`.files`) and output folders
that are never half-written and never replace what wam_mic did not write (:mod:`.folders`)."""

from wam_mic.storage.files import atomic_path, storage_error, write_bytes, write_text
from wam_mic.storage.folders import (
    MANIFEST,
    RUN_FIGURES,
    OutputFolder,
    claim_folder,
    folder_lock,
    read_manifest,
)

__all__ = [
    "MANIFEST",
    "RUN_FIGURES",
    "OutputFolder",
    "atomic_path",
    "claim_folder",
    "folder_lock",
    "read_manifest",
    "storage_error",
    "write_bytes",
    "write_text",
]

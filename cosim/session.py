"""The orchestrator's side of a run's session with its controller: which key signs the link.

Signing is on by default for a spawned controller: :func:`run_signing` makes a fresh 32-byte key
for the run (``secrets``), in a private temp folder (mode 0700, ``mrs-key-<pid>-*``, see
cosim/tempdirs.py) as a file of mode 0600, and the orchestrator hands its path to the controller
it starts (``--signing-key``); the key itself is never printed or logged, and the folder is
removed when the run ends (stale ones of killed runs are swept at the next start). Without
signing, a MAVLink link on loopback is open to every local process.

* ``link.signing: off``: unsigned, for ground-station tooling that cannot sign.
* ``controller.signing_key: FILE``: that key (spawned or attached controller).
* attached controller (``controller.address``) without a key: unsigned, with a warning in the
  summary (the orchestrator cannot hand a key to a process it did not start).
"""
from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Optional


@dataclass
class RunSigning:
    """The key file of a run's link (None: unsigned), the temp folder to remove, a warning."""

    key_file: Optional[Path] = None
    temp_dir: Optional[Path] = None
    warning: str = ""

    def close(self) -> None:
        """Remove the per-run key (and its folder). Idempotent, never raises."""
        if self.temp_dir is not None:
            shutil.rmtree(self.temp_dir, ignore_errors=True)
            self.temp_dir = None


def run_signing(scenario) -> RunSigning:
    """How this run's link is signed (see the module docstring)."""
    from interfaces.link import write_signing_key

    from .tempdirs import make_tempdir, sweep_stale

    c = scenario.controller
    if scenario.link.signing == "off":
        return RunSigning()
    if c.signing_key:
        return RunSigning(Path(c.signing_key))
    if c.address:
        return RunSigning(warning=f"the link to the attached controller at {c.address} is unsigned: any local "
                                  f"process can send it frames (give controller.signing_key to sign it)")
    sweep_stale("key")
    folder = make_tempdir("key")
    key_file = folder / "signing.key"
    write_signing_key(key_file)
    return RunSigning(key_file, folder)


__all__ = ["RunSigning", "run_signing"]

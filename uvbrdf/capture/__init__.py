"""Sec. 4's capture: the forward model, then four rooms: the target, the capture's files,
alignment and intake, and the simulator.

At the top, what every room shares:

- :mod:`~uvbrdf.capture.image_formation`, the one image-formation model (irradiance, flash
  fall-off, BRDF times cosine over r^2, which pixels count);
  :mod:`~uvbrdf.capture.shading` (rendering tabulated SV-BRDFs with it);
  :mod:`~uvbrdf.capture.geometry` (:class:`~uvbrdf.capture.geometry.CaptureGeometry`, held by
  the stack and the reconstruction) and :mod:`~uvbrdf.capture.stack`
  (:class:`~uvbrdf.capture.stack.AlignedStack`, what a capture gives the reconstruction).

The rooms, each importing only from the top and the rooms before it (``uvbrdf.layers``):

1. :mod:`uvbrdf.capture.printed_target`: the printable four-board target (its geometry, its
   printed reflectance, the sheet).
2. :mod:`uvbrdf.capture.files`: the capture format and the files it reads (capture folders and
   their JSON Schema, photo files, a phone's source photos, EXIF, MaterialGAN's public captures).
3. :mod:`uvbrdf.capture.alignment`: boards -> poses -> rectification -> an aligned stack, in
   memory or streamed into chunks; a phone's camera calibration and radiometry.
4. :mod:`uvbrdf.capture.ingest`: a folder of phone photos or a video to a capture folder
   (``uvbrdf init``), keeping the frames in which alignment finds the target.
5. :mod:`uvbrdf.capture.simulator`: synthetic samples, the simulated hand-held phone, photo
   rendering, the simulated captures and their ground truth, the few-photo test scenes.

The modules' former addresses (``uvbrdf.capture.align``, ``uvbrdf.capture.simulate``, ...:
every module now in a room, :data:`MOVED`) still import, as the same module objects, with a
``DeprecationWarning`` (once per address and process) naming the new one; they go in the next
release.

>>> import sys, warnings
>>> _ = sys.modules.pop("uvbrdf.capture.target_layout", None)
>>> with warnings.catch_warnings(record=True) as caught:
...     warnings.simplefilter("always")
...     import uvbrdf.capture.target_layout as old
>>> import uvbrdf.capture.printed_target.target_layout as new
>>> old is new, caught[0].category.__name__
(True, 'DeprecationWarning')
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
import warnings
from types import ModuleType

#: room -> the modules it holds (their former address: ``uvbrdf.capture.<module>``)
ROOM_MODULES: dict[str, tuple[str, ...]] = {
    "printed_target": ("target_layout", "target_pattern", "target"),
    "files": ("capture_schema", "exif", "photo_io", "capture_io", "source_photos", "materialgan"),
    "alignment": ("pose", "detect", "rectify", "radiometry", "align", "calibrate", "chunked"),
    "ingest": ("video_frames", "intake"),
    "simulator": ("scene", "ground_truth", "hand_held", "photo_render", "simulate",
                  "fewphoto_scenes"),
}

#: former dotted address -> the module's address now
MOVED: dict[str, str] = {f"{__name__}.{module}": f"{__name__}.{room}.{module}"
                         for room, modules in ROOM_MODULES.items() for module in modules}


class _MovedModuleLoader(importlib.abc.Loader):
    """Loads a former address as the module at its new one, with a DeprecationWarning."""

    def __init__(self) -> None:
        self.spec: importlib.machinery.ModuleSpec | None = None

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        new = MOVED[spec.name]
        # stacklevel 2 skips the import machinery's frames: the warning names the importing line
        warnings.warn(f"{spec.name} has moved to {new}; import it from there (the former address "
                      "goes in the next release)", DeprecationWarning, stacklevel=2)
        module = importlib.import_module(new)
        self.spec = module.__spec__
        return module

    def exec_module(self, module: ModuleType) -> None:
        """Nothing to run (the module ran at its new address); give it back its own spec, which
        the import system replaced with the former address's."""
        module.__spec__ = self.spec


class _MovedModuleFinder(importlib.abc.MetaPathFinder):
    """Finds the former addresses of the modules that moved into a room (:data:`MOVED`)."""

    def find_spec(self, fullname: str, path: object = None,
                  target: object = None) -> importlib.machinery.ModuleSpec | None:
        if fullname not in MOVED:
            return None
        return importlib.util.spec_from_loader(fullname, _MovedModuleLoader())


if not any(isinstance(f, _MovedModuleFinder) for f in sys.meta_path):
    sys.meta_path.insert(0, _MovedModuleFinder())

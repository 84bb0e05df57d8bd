"""The ``skyjax`` command line: ``skyjax render`` writes a sky as EXR (linear) and PNG (preview).

How a command meets its user:

- Every argument, path and file is checked before any computation; a bad one is refused in one
  line naming the option and what it must be, with exit code 2 (``CommandLineError`` and the
  parser's own errors).
- Outputs are checked before computing too: the folder is writable, the path is not a folder, and
  the disk has room for the estimated output. Every file is written atomically, and a render's EXR
  and PNG as one unit (:func:`skyjax._files.atomic_paths`): a failure or Ctrl-C leaves the
  previous files as they were and no partial file.
- A failure during the work (a full disk, an error raised inside a compiled program) is one line
  with exit code 1; Ctrl-C is exit code 130; neither prints a traceback (``SKYJAX_DEBUG=1`` shows
  it). XLA's C++ log lines are silenced before JAX loads.
- Memory is bounded: the view rays are computed in chunks sized to ``--memory-budget``
  (:func:`rays_for_memory`).
"""

from __future__ import annotations

import argparse
import importlib
import contextlib
import dataclasses
import json
import logging
import math
import os
import re
import shutil
import signal
import sys
import tempfile
import threading
import time
import warnings

import numpy as np

# The package's names load on first use (skyjax/__init__.py), so that --help and argument errors
# come before JAX is imported.
import skyjax

from ._files import TEMPORARY_PREFIX, atomic_path, atomic_paths

RENDER_HELP = """Render a clear sky and write it as OpenEXR (linear, absolute units) and PNG.

Angles are in degrees, altitude in metres, wavelengths in nm. The EXR holds linear sRGB
(R, G, B, from the spectrum with the CIE 1931 observer, in W m^-2 sr^-1 x nm) and the
spectral radiance [W m^-2 sr^-1 nm^-1] in spectral-layout channels; its header carries the
sun position, atmosphere and configuration."""

MEMORY_ENV = "SKYJAX_MEMORY_BUDGET_GB"
DEFAULT_MEMORY_BUDGET_GB = 2.0
DEBUG_ENV = "SKYJAX_DEBUG"


class CommandLineError(Exception):
    """A bad argument found after parsing: printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (the usage is one ``--help`` away)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


class _Help(argparse.ArgumentDefaultsHelpFormatter):
    """Defaults in the help, except where the text already says them (or there is none)."""

    def _get_help_string(self, action):
        if action.default is None or "default:" in (action.help or "") or action.default == []:
            return action.help
        return super()._get_help_string(action)


def _range_type(name, low, high, kind=float, low_open=False):
    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number in {_interval(low, high, low_open)}, got {text!r}")
        if not math.isfinite(value) or value < low or value > high or (low_open and value == low):
            raise argparse.ArgumentTypeError(f"{name} must be in {_interval(low, high, low_open)}, got {text}")
        return value

    return parse


def _interval(low, high, low_open):
    return f"{'(' if low_open else '['}{low}, {high}]"


def _wavelengths(text):
    """``rgb`` (680, 550, 440 nm), ``spectral:N`` (N samples 380-780 nm) or a comma list."""
    if text == "rgb":
        return (680.0, 550.0, 440.0)
    if text.startswith("spectral:"):
        try:
            n = int(text.split(":", 1)[1])
        except ValueError:
            n = 0
        if not 2 <= n <= 200:
            raise argparse.ArgumentTypeError(f"--wavelengths spectral:N needs N in [2, 200], got {text!r}")
        step = 400.0 / n
        return tuple(380.0 + step * (i + 0.5) for i in range(n))
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if not values or any(not (360.0 <= v <= 830.0) for v in values):
        raise argparse.ArgumentTypeError(
            f"--wavelengths must be 'rgb', 'spectral:N' or a comma list of wavelengths in [360, 830] nm, got {text!r}"
        )
    return values


def _sun_range(name, low, high):
    """``VALUE`` or ``START:STOP:COUNT`` (COUNT values from START to STOP inclusive) [deg]."""
    single = _range_type(name, low, high)

    def parse(text):
        parts = text.split(":")
        if len(parts) == 1:
            return (single(parts[0]),)
        if len(parts) == 3:
            start, stop = single(parts[0]), single(parts[1])
            try:
                count = int(parts[2])
            except ValueError:
                count = 0
            if not 1 <= count <= 100000:
                raise argparse.ArgumentTypeError(f"{name} START:STOP:COUNT needs COUNT in [1, 100000], got {text!r}")
            return tuple(float(v) for v in np.linspace(start, stop, count))
        raise argparse.ArgumentTypeError(f"{name} must be VALUE or START:STOP:COUNT in [{low}, {high}] deg, got {text!r}")

    return parse


def _map_size(text):
    try:
        rows, cols = (int(v) for v in text.lower().split("x"))
    except ValueError:
        rows = cols = 0
    if not (2 <= rows <= 4096 and 1 <= cols <= 8192):
        raise argparse.ArgumentTypeError(f"--map-size must be ROWSxCOLS with ROWS in [2, 4096] and COLS in [1, 8192], got {text!r}")
    return rows, cols


def _ozone(text):
    """``on`` (Earth's standard column, 300 DU), ``off`` (none) or a column in [0, 1000] DU."""
    if text == "on":
        return "on"
    if text == "off":
        return 0.0
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and 0.0 <= value <= 1000.0):
        raise argparse.ArgumentTypeError(f"--ozone must be 'on', 'off' or a column in [0, 1000] DU, got {text!r}")
    return value


def _memory_budget(text):
    value = _range_type("--memory-budget", 0.1, 10000.0)(text)
    return value


def _default_memory_budget():
    text = os.environ.get(MEMORY_ENV)
    if text is None or text == "":
        return DEFAULT_MEMORY_BUDGET_GB
    try:
        return _memory_budget(text)
    except argparse.ArgumentTypeError as e:
        raise CommandLineError(f"${MEMORY_ENV}: {e}") from None


# The names of SkyConfig.preset (skyjax._config.PRESETS; tests/test_cli.py checks they agree), here
# so that --help needs no JAX.
PRESET_NAMES = ("default", "fast", "single", "seed", "draft", "high", "reference")

# --scattering NAME -> the scattering method class exported by skyjax (skyjax._methods). A new
# method is one more entry; its fields are reachable with --scattering-option FIELD=VALUE.
SCATTERING_METHODS = {"single": "SingleScattering", "isotropic": "IsotropicMultiple", "exact": "ExactOrders",
                      "ordinates": "DiscreteOrdinates"}

# Options that set one field of the scattering method: (option, dest, field, parse, help).
METHOD_OPTIONS = (
    ("--orders", "orders", "orders", int, "highest scattering order of --scattering exact (ExactOrders.orders), >= 2"),
    ("--n-omega", "n_omega", "n_omega", int, "sampling directions of every gathered scattering (ExactOrders.n_omega)"),
    ("--phase-normalization", "phase_normalization", "phase_normalization", None,
     "normalise the phase functions over the n_omega directions (ExactOrders.phase_normalization)"),
    ("--method-shells", "method_shells", "shells", int, "sampling shells of the method's table rays "
     "(IsotropicMultiple.shells, ExactOrders.shells)"),
)

# Atmosphere options: (dest, keyword of skyjax.Atmosphere.earth). Every atmosphere a command
# builds takes these keywords when given; a new option is one more row.
ATMOSPHERE_OPTIONS = (
    ("aerosol_density", "aerosol_density"),
    ("aod", "aod_550"),
    ("angstrom_exponent", "angstrom_exponent"),
    ("single_scattering_albedo", "single_scattering_albedo"),
    ("ozone", "ozone_du"),
    ("ground_albedo", "ground_albedo"),
)


def _add_config_options(p, shells, method):
    group = p.add_mutually_exclusive_group()
    group.add_argument("--preset", choices=PRESET_NAMES, default=None,
                       help="a quality preset of skyjax.SkyConfig.preset (docs/accuracy.md#quality-presets) instead of "
                            "the default configuration")
    group.add_argument("--config", metavar="FILE", default=None,
                       help="a configuration as JSON: what 'skyjax plan --write FILE' or SkyConfig.to_dict() writes "
                            "(a plan's float64 dtype is applied)")
    p.add_argument("--shells", type=_range_type("--shells", 2, 10000, int), default=None,
                   help=f"number of sampling shells, in [2, 10000] (default: {shells}, or the preset's or file's)")
    scattering = p.add_mutually_exclusive_group()
    scattering.add_argument("--scattering", choices=tuple(SCATTERING_METHODS), default=None,
                            help="scattering method: 'single' (order 1, black ground), 'isotropic' (all orders >= 2 "
                                 "from an isotropic table, with ground reflection), 'exact' (orders 2..--orders "
                                 "exactly), 'ordinates' (every order by discrete ordinates, DiscreteOrdinates: the "
                                 "accurate one; its fields by --scattering-option, e.g. streams=16) "
                                 f"(default: {method}, or the preset's or file's method)")
    scattering.add_argument("--multiple-scattering", choices=("isotropic", "none"), default=None,
                            help="older spelling: 'isotropic' = --scattering isotropic, 'none' = --scattering single")
    for option, dest, _, kind, text in METHOD_OPTIONS:
        if kind is None:
            p.add_argument(option, dest=dest, action="store_true", default=None, help=text)
        else:
            p.add_argument(option, dest=dest, type=_range_type(option, 1, 100000, int), default=None, help=text)
    p.add_argument("--scattering-option", metavar="FIELD=VALUE", action="append", default=[],
                   help="set any field of the scattering method (repeatable; VALUE as JSON, e.g. "
                        "table_shape=[16,32,16,8] or direction_set=\"gauss\")")
    p.add_argument("--dtype", choices=("float32", "float64"), default=None,
                   help="floating point type of the computation (default: float32, or the --config plan's)")
    p.add_argument("--memory-budget", type=_memory_budget, default=None, metavar="GB",
                   help=f"memory the command may use [GB], in [0.1, 10000]: the view rays are computed in chunks "
                        f"that fit beside the ~1.1 GB of the process itself (default: ${MEMORY_ENV} or "
                        f"{DEFAULT_MEMORY_BUDGET_GB:g})")


def _load_config_file(path):
    """(SkyConfig, dtype or None) of a --config file."""
    try:
        with open(path) as f:
            fields = json.load(f)
        dtype = None
        if isinstance(fields, dict) and isinstance(fields.get("config"), dict):
            dtype = fields.get("dtype")  # a plan, or a file header
            fields = fields["config"]
        if not isinstance(fields, dict):
            raise ValueError("the file holds no configuration object")
        if dtype not in (None, "float32", "float64"):
            raise ValueError(f"dtype must be 'float32' or 'float64', got {dtype!r}")
        return skyjax.SkyConfig.from_dict(fields), dtype
    except OSError as e:
        raise CommandLineError(f"--config {path}: {e.strerror or e}") from None
    except (ValueError, TypeError) as e:
        raise CommandLineError(f"--config {path}: {_one_line(e)}") from None


def _scattering_value(text):
    field, sep, value = text.partition("=")
    if not sep or not field.strip():
        raise CommandLineError(f"--scattering-option must be FIELD=VALUE, got {text!r}")
    try:
        parsed = json.loads(value)
    except ValueError:
        parsed = value  # a bare word: a string
    if isinstance(parsed, list):
        parsed = tuple(parsed)
    return field.strip(), parsed


def _scattering(args, method):
    """``method`` (the base configuration's) changed as --scattering and the method options say."""
    name = args.scattering or {"isotropic": "isotropic", "none": "single", None: None}[args.multiple_scattering]
    if name is not None:
        cls = getattr(skyjax, SCATTERING_METHODS[name])
        method = method if type(method) is cls else cls()
    cls = type(method)
    fields = {f.name for f in dataclasses.fields(cls)}
    changes, sources = {}, {}
    for option, dest, field, _, _ in METHOD_OPTIONS:
        if getattr(args, dest, None) is not None:
            changes[field], sources[field] = getattr(args, dest), option
    for text in args.scattering_option:
        field, value = _scattering_value(text)
        changes[field], sources[field] = value, f"--scattering-option {field}"
    for field, option in sources.items():
        if field not in fields:
            have = ", ".join(sorted(fields)) or "none"
            raise CommandLineError(f"{option} sets {field}, which {cls.__name__} does not have (its fields: {have}); "
                                   f"choose a method with --scattering")
    if not changes:
        return method
    try:
        return dataclasses.replace(method, **changes)
    except (ValueError, TypeError) as e:
        raise CommandLineError(f"{', '.join(sources.values())}: {_one_line(e)}") from None


def _base_config(args, shells, method):
    """(configuration, dtype) of --config, --preset or the command line's default (``shells``
    shells, the scattering ``method``), with --shells, --scattering and the method options applied
    when given."""
    dtype = None
    if args.config is not None:
        config, dtype = _load_config_file(args.config)
    elif args.preset is not None:
        config = skyjax.SkyConfig.preset(args.preset)
    else:
        config = skyjax.SkyConfig(shell_count=shells, scattering=method)
    try:
        if args.shells is not None:
            config = config.replace(shell_count=args.shells)
        config = config.replace(scattering=_scattering(args, config.scattering))
    except ValueError as e:
        raise CommandLineError(_one_line(e)) from None
    return config, args.dtype or dtype or "float32"


def _atmosphere(args, wavelengths, **keywords):
    """``skyjax.Atmosphere.earth`` at ``wavelengths`` with the options of ``ATMOSPHERE_OPTIONS``
    that the command has and the user gave (``keywords`` override them)."""
    for dest, keyword in ATMOSPHERE_OPTIONS:
        value = getattr(args, dest, None)
        if value is not None and keyword not in keywords:
            keywords[keyword] = skyjax.STANDARD_OZONE_COLUMN_DU if value == "on" else value
    try:
        return skyjax.Atmosphere.earth(wavelengths, **keywords)
    except (ValueError, TypeError) as e:
        raise CommandLineError(_one_line(e)) from None


# Memory of the view rays. Each ray of a chunk holds about BYTES_PER_RAY_SAMPLE bytes per sample
# point (2 per shell) and wavelength at float32 while it is computed: 29 float32 values measured
# (peak RSS of 512 x 256 renders, 40 shells, 3 and 8 wavelengths, chunks of 4096-65536 rays:
# 7.9-9.2 kB per ray and wavelength; docs/cli.md#memory), taken as 32. The process itself (Python,
# JAX, compiling the program, the tables, the image) takes about RESERVED_BYTES besides: 0.8-1.0 GB
# measured (experiments/bench_memory.py: a 2 GB budget with 0.7 GB reserved gave 1.99-2.15 GB).
BYTES_PER_RAY_SAMPLE = 32 * 4
RESERVED_BYTES = 1.1e9
MIN_RAY_BATCH = 64
# A fit holds each ray's values for the forward pass and one tangent per parameter and exposure
# (len(--fit) + 2 copies) and, under jax.linearize, more again: the photograph fit of docs/cli.md
# (2 parameters, 24 shells, 3 channels) peaked at 1.54 GB with chunks of 3175 rays and 2.19 GB with
# 7142 (164 kB per ray against the 126 kB of 4 copies), its --model map at 2.01 GB with one chunk of
# 4608 (experiments/bench_memory.py). Twice the copies keeps both under the default 2 GB.
FIT_RAY_COPIES = 2.0


def rays_for_memory(config, num_wavelengths: int, budget_bytes: float, *, parallel: int = 1, itemsize: int = 4) -> int:
    """View rays per chunk (``SkyConfig.ray_batch_size``) so that a process computing ``parallel``
    chunks at once (skies of a batch, tangents of a fit's Jacobian) stays within ``budget_bytes``
    in all: what ``RESERVED_BYTES`` leaves goes to the rays; at least ``MIN_RAY_BATCH`` (a budget
    near or below the reserve is then exceeded), at most the configuration's own ``ray_batch_size``."""
    per_ray = BYTES_PER_RAY_SAMPLE * (itemsize / 4) * num_wavelengths * (2 * config.shell_count + 2) * parallel
    rays = int(max(budget_bytes - RESERVED_BYTES, 0.0) // per_ray)
    limit = config.ray_batch_size or 1 << 30
    return int(min(max(rays, MIN_RAY_BATCH), limit))


def _budgeted(config, args, num_wavelengths, dtype, parallel=1):
    budget = (args.memory_budget or _default_memory_budget()) * 1e9
    itemsize = 8 if dtype == "float64" else 4
    return config.replace(ray_batch_size=rays_for_memory(config, num_wavelengths, budget, parallel=parallel,
                                                         itemsize=itemsize))


# ---------------------------------------------------------------------------------------------
# Output paths, checked before any work.


def _existing_ancestor(path):
    probe = os.path.abspath(path)
    while not os.path.exists(probe):
        parent = os.path.dirname(probe)
        if parent == probe:
            break
        probe = parent
    return probe


def _writable_folder(folder, option):
    """The folder that will hold an output (it or its nearest existing parent, where the missing
    folders will be made) is a folder we can write in; returns the existing one."""
    probe = _existing_ancestor(folder)
    if not os.path.isdir(probe):
        raise CommandLineError(f"{option}: {probe} is a file, not a folder")
    try:
        fd, tmp = tempfile.mkstemp(prefix=TEMPORARY_PREFIX, dir=probe)
        os.close(fd)
        os.remove(tmp)
    except OSError as e:
        raise CommandLineError(f"{option}: cannot write in the folder {probe}: {e.strerror or e}") from None
    return probe


def _check_free_space(folder, option, needed_bytes):
    free = shutil.disk_usage(folder).free
    if free < needed_bytes:
        raise CommandLineError(f"{option}: the disk of {folder} has {free / 1e6:.1f} MB free, the output needs about "
                               f"{needed_bytes / 1e6:.1f} MB")


def _check_output_files(paths, option, needed_bytes):
    """Each path can be written (not a folder, in a writable folder) and the disk has room."""
    for path in paths:
        if os.path.isdir(path):
            raise CommandLineError(f"{option} {path} is a folder; give a file name")
    folder = _writable_folder(os.path.dirname(os.path.abspath(paths[0])), option)
    _check_free_space(folder, option, needed_bytes)


def _check_suffix(path, suffix, option):
    if not path.lower().endswith(suffix):
        raise CommandLineError(f"{option} must end in {suffix}, got {path!r}")


def _exr_bytes(rows, cols, num_wavelengths):
    """Upper bound of a render's EXR (float32, 3 + L channels, before compression) and PNG."""
    return rows * cols * (4 * (3 + num_wavelengths) + 3) + 65536


def _image_size(args):
    return (args.height, args.height) if args.projection == "fisheye" else (args.height, args.width)


# ---------------------------------------------------------------------------------------------
# Errors as one line.

_EQUINOX_MESSAGE = re.compile(r"(?:EquinoxRuntimeError|EqxRuntimeError): (.+)")


def _one_line(error) -> str:
    """The message of ``error`` as one line: for an error raised inside a compiled program
    (``eqx.error_if`` through a callback, ``INTERNAL: CpuCallback error ...``) the check's own
    message, else the first line of the text."""
    text = str(error)
    found = _EQUINOX_MESSAGE.search(text)
    if found:
        return found.group(1).strip()
    if isinstance(error, OSError) and error.strerror:
        return f"{error.filename}: {error.strerror}" if error.filename else error.strerror
    lines = [line.strip() for line in text.strip().splitlines() if line.strip()]
    return lines[0] if lines else type(error).__name__


def _quiet_native_logs():
    """Keep XLA's C++ log lines (e.g. the "Very slow compile? ... file a bug" banner) and JAX's log
    of a failed callback off the terminal: the command reports errors itself. Set before JAX is
    imported; a user's own TF_CPP_MIN_LOG_LEVEL is kept."""
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
    os.environ.setdefault("GLOG_minloglevel", "3")
    for name in ("jax._src.callback", "jax._src.xla_bridge", "absl"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


@contextlib.contextmanager
def _dtype_scope(dtype):
    if dtype == "float64":
        with importlib.import_module("jax").enable_x64(True):
            yield
    else:
        yield



def _add_sky_options(p, method_default):
    p.add_argument("--altitude", type=_range_type("--altitude", 0.0, 1.0e8), default=10.0,
                   help="viewer altitude above the ground [m], in [0, 1e8]")
    p.add_argument("--aerosol-density", type=_range_type("--aerosol-density", 0.0, 1000.0), default=1.0,
                   help="aerosol density multiplier (1 = default Earth aerosol), in [0, 1000]")
    p.add_argument("--aod", type=_range_type("--aod", 0.0, 10.0), default=None,
                   help="aerosol optical depth at 550 nm (vertical, above the ground), in [0, 10] (default: "
                        "skyjax.Atmosphere.earth's 0.0053, a very clean sky; a clear continental day is 0.05-0.15); "
                        "--aerosol-density multiplies it")
    p.add_argument("--angstrom-exponent", type=_range_type("--angstrom-exponent", -1.0, 4.0), default=None,
                   help="aerosol Angstrom exponent: optical depth ~ wavelength^-alpha, in [-1, 4] (default 0; "
                        "continental aerosol 1-1.5)")
    p.add_argument("--single-scattering-albedo", type=_range_type("--single-scattering-albedo", 0.0, 1.0, low_open=True),
                   default=None, help="aerosol single-scattering albedo, in (0, 1] (default 0.9)")
    p.add_argument("--ozone", type=_ozone, default=None,
                   help="ozone column: 'on' (300 DU, Earth's standard; it keeps the twilight zenith blue), 'off', or "
                        "a column in [0, 1000] DU (default: skyjax.Atmosphere.earth's 300 DU)")
    p.add_argument("--projection", choices=("equirectangular", "fisheye"), default="equirectangular",
                   help="image projection")
    p.add_argument("--width", type=_range_type("--width", 1, 16384, int), default=512,
                   help="image width [pixels] (equirectangular), in [1, 16384]")
    p.add_argument("--height", type=_range_type("--height", 1, 8192, int), default=256,
                   help="image height [pixels] (fisheye images are height x height), in [1, 8192]")
    p.add_argument("--wavelengths", type=_wavelengths, default="rgb",
                   help="'rgb' (680, 550, 440 nm), 'spectral:N' (N samples in 380-780 nm) or a comma list [nm]")
    _add_config_options(p, shells=40, method="ordinates")
    p.add_argument("--ground-albedo", type=_range_type("--ground-albedo", 0.0, 1.0), default=0.1,
                   help="Lambertian ground albedo (with a multiple-scattering method), in [0, 1]")
    p.add_argument("--method", choices=("pixel", "map"), default=method_default,
                   help="'pixel': one ray per pixel; 'map': interpolate the sky map (--map-size)")
    p.add_argument("--map-size", type=_map_size, default=(64, 128),
                   help="sky map rows x columns for --method map (rows spread over the image's elevations)")
    p.add_argument("--no-sun-disk", action="store_true", help="do not draw the sun's disk")
    p.add_argument("--exposure", type=_range_type("--exposure", 0.0, 1.0e12, low_open=True), default=None,
                   help="PNG exposure multiplier on linear sRGB (default: automatic)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="skyjax", description="Physically based clear skies (JAX).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    render = sub.add_parser("render", help="render one sky to EXR and PNG", description=RENDER_HELP,
                            formatter_class=_Help)
    render.add_argument("--sun-elevation", type=_range_type("--sun-elevation", -90.0, 90.0), default=20.0,
                        help="sun elevation above the horizon [deg], in [-90, 90]")
    render.add_argument("--sun-azimuth", type=_range_type("--sun-azimuth", -360.0, 360.0), default=180.0,
                        help="sun azimuth, clockwise from north [deg], in [-360, 360]")
    _add_sky_options(render, "pixel")
    render.add_argument("--output", "-o", default="sky.exr", help="output EXR path; the PNG is written beside it")

    batch = sub.add_parser("batch", help="render many skies over sun angles into a folder", description=BATCH_HELP,
                           formatter_class=_Help)
    batch.add_argument("--sun-elevation", type=_sun_range("--sun-elevation", -90.0, 90.0), default="0:60:7",
                       help="sun elevations [deg]: VALUE or START:STOP:COUNT, in [-90, 90]")
    batch.add_argument("--sun-azimuth", type=_sun_range("--sun-azimuth", -360.0, 360.0), default="180",
                       help="sun azimuths [deg]: VALUE or START:STOP:COUNT (every elevation with every azimuth)")
    _add_sky_options(batch, "map")
    batch.add_argument("--batch-size", type=_range_type("--batch-size", 1, 4096, int), default=8,
                       help="skies computed together per device, in [1, 4096]")
    batch.add_argument("--contact-sheet", action="store_true", help="also write contact_sheet.png (common exposure)")
    batch.add_argument("--output", "-o", default="skies", help="output folder (created; a rerun resumes)")
    _add_fit_parser(sub)
    _add_plan_parser(sub)
    return parser


PLAN_HELP = """Pick the cheapest configuration whose measured error meets an accuracy target over a scene.

The error is the relative sky radiance error against the float64 reference configuration (median,
95th percentile or maximum over the sky above the horizon), from the measured error model of
skyjax.plan (docs/planning.md). Prints every candidate with its predicted error and measured
times (512 views, 2-core CPU), the choice marked."""


def _pair(name, low, high):
    """``VALUE`` or ``LOW:HIGH``, both in [low, high]."""
    single = _range_type(name, low, high)

    def parse(text):
        parts = text.split(":")
        if len(parts) not in (1, 2):
            raise argparse.ArgumentTypeError(f"{name} must be VALUE or LOW:HIGH in [{low}, {high}], got {text!r}")
        values = tuple(single(v) for v in parts)
        if values[0] > values[-1]:
            raise argparse.ArgumentTypeError(f"{name} LOW:HIGH needs LOW <= HIGH, got {text!r}")
        return (values[0], values[-1])

    return parse


def _add_plan_parser(sub):
    p = sub.add_parser("plan", help="the cheapest configuration that meets an accuracy target", description=PLAN_HELP,
                       formatter_class=_Help)
    p.add_argument("--target", type=_range_type("--target", 0.0, 1.0, low_open=True), default=0.1,
                   help="relative radiance error to meet, in (0, 1]")
    p.add_argument("--metric", choices=("median", "p95", "max"), default="p95",
                   help="statistic of the error over the sky that must meet --target")
    p.add_argument("--sun-elevation", type=_pair("--sun-elevation", -90.0, 90.0), default="10:90",
                   help="sun elevations [deg]: VALUE or LOW:HIGH")
    p.add_argument("--aerosol-density", type=_pair("--aerosol-density", 0.0, 1000.0), default="0:1",
                   help="aerosol density multipliers (1 = default Earth aerosol): VALUE or LOW:HIGH")
    p.add_argument("--altitude", type=_range_type("--altitude", 0.0, 1.0e8), default=10.0,
                   help="viewer altitude above the ground [m]")
    p.add_argument("--wavelengths", type=_wavelengths, default="rgb",
                   help="'rgb' (680, 550, 440 nm), 'spectral:N' (N samples in 380-780 nm) or a comma list [nm]")
    p.add_argument("--ground-albedo", type=_range_type("--ground-albedo", 0.0, 1.0), default=0.3,
                   help="largest ground albedo")
    p.add_argument("--calls", type=_range_type("--calls", 1, 10**12, int), default=None,
                   help="rank by compile + CALLS x steady time (default: steady time only)")
    p.add_argument("--write", metavar="FILE", default=None,
                   help="also write the chosen configuration as JSON, for 'skyjax render --config FILE' and "
                        "SkyConfig.from_dict")


def _plan(args) -> int:
    if args.write is not None:
        _check_output_files([args.write], "--write", 65536)
    try:
        scene = skyjax.Scene(sun_elevation_deg_range=args.sun_elevation, aerosol_density_range=args.aerosol_density,
                             viewer_altitude_m=args.altitude, wavelengths_nm=args.wavelengths,
                             ground_albedo_max=args.ground_albedo)
        p = skyjax.plan(min(args.target, 0.999), scene, metric=args.metric, calls=args.calls)
    except ValueError as e:
        print(f"skyjax plan: {_one_line(e)}", file=sys.stderr)
        return 1
    print(skyjax.describe_plan(p))
    print(f"config: {p.config.spelling()}" + ("  # float64: --config applies it" if p.dtype == "float64" else ""))
    if args.write is not None:
        _write_json_atomic(args.write, {"config": p.config.to_dict(), "dtype": p.dtype, "target": args.target,
                                        "metric": args.metric, "candidate": p.name,
                                        "predicted_error": p.predicted_error})
        print(f"wrote {args.write}")
    return 0


# The default method of render, batch and fit: every order by discrete ordinates (0.1-0.5 % from
# DISORT and the Monte Carlo; a second default render 4.4 s, as with the isotropic table). On a
# 128 x 64 default render (aod 0.15, g 0.8) the fit with it found 0.1514 / 0.7996 in 29.7 s, the
# isotropic table 0.126 / 0.782 (rms log residual 0.119 against 0.0024) in 21.6 s.
def _sky_config(args, projection_low_deg):
    config, dtype = _base_config(args, 40, skyjax.DiscreteOrdinates())
    return config.replace(map_shape=args.map_size, elevation_range_deg=(projection_low_deg, 90.0)), dtype


# Set by the SIGINT handler: a Ctrl-C that lands while Python runs a callback of JAX's (its
# garbage-collection hook, where Python prints "Exception ignored" and drops the
# KeyboardInterrupt) is still honoured at the next message, before anything is written.
_INTERRUPTED = [False]


def _on_interrupt(signum, frame):
    _INTERRUPTED[0] = True
    raise KeyboardInterrupt


def _unraisable(hook):
    def quiet(unraisable):
        if issubclass(unraisable.exc_type, KeyboardInterrupt):
            return  # recorded by _on_interrupt; honoured at the next message
        hook(unraisable)
    return quiet


@contextlib.contextmanager
def _interrupts_recorded():
    """Ctrl-C ends the command with exit code 130 even where Python would drop it."""
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, _on_interrupt) if main_thread else None
    hook = sys.unraisablehook
    sys.unraisablehook = _unraisable(hook)
    _INTERRUPTED[0] = False
    try:
        yield
    finally:
        sys.unraisablehook = hook
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


def _say(text):
    if _INTERRUPTED[0]:
        raise KeyboardInterrupt
    print(text, file=sys.stderr, flush=True)


def _render(args) -> int:
    _check_suffix(args.output, ".exr", "--output")
    wavelengths = args.wavelengths if isinstance(args.wavelengths, tuple) else _wavelengths(args.wavelengths)
    png = os.path.splitext(args.output)[0] + ".png"
    rows, cols = _image_size(args)
    _check_output_files([args.output, png], "--output", _exr_bytes(rows, cols, len(wavelengths)))
    config, dtype = _sky_config(args, -90.0 if args.projection == "equirectangular" else 0.0)
    config = _budgeted(config, args, len(wavelengths), dtype)
    with _dtype_scope(dtype):
        atmosphere = _atmosphere(args, wavelengths)
        sun = skyjax.sun_direction(args.sun_azimuth, args.sun_elevation)
        flag = skyjax.twilight_flag(config.scattering, sun)
        if flag:
            _say(f"skyjax render: warning: {flag}")
        start = time.perf_counter()
        _say(f"skyjax render: {args.projection} {cols} x {rows}, {len(wavelengths)} wavelengths, "
             f"sun at {args.sun_elevation:g} deg elevation, {args.sun_azimuth:g} deg azimuth; compiling and computing "
             f"({config.ray_batch_size} rays at a time) ...")
        image = skyjax.render_image(
            atmosphere, sun, config, projection=args.projection, width=args.width, height=args.height,
            altitude_m=args.altitude, method=args.method, sun_disk=not args.no_sun_disk, units="absolute",
        )
        spectral = np.asarray(image.radiance, dtype=np.float32)
        mask = np.asarray(image.mask)
    _say(f"skyjax render: computed in {time.perf_counter() - start:.1f} s (compilation included); writing")
    rgb = np.asarray(skyjax.linear_srgb_from_spectrum(spectral, wavelengths))
    metadata = {
        "sun_azimuth_deg": args.sun_azimuth,
        "sun_elevation_deg": args.sun_elevation,
        "viewer_altitude_m": args.altitude,
        "projection": args.projection,
        "units": "W m^-2 sr^-1 nm^-1 (spectral); linear sRGB = CIE 1931 integral of the spectrum",
        "atmosphere": atmosphere.to_dict(),
        "config": config.to_dict(),
        "dtype": dtype,
        "skyjax_version": skyjax.__version__,
        **({"accuracy_warning": flag} if flag else {}),
    }
    with atomic_paths([args.output, png]) as (exr_tmp, png_tmp):
        skyjax.write_exr(exr_tmp, rgb, spectral=spectral, wavelengths_nm=wavelengths, metadata=metadata,
                         emissive_units=skyjax.EMISSIVE_UNITS)
        skyjax.write_png(png_tmp, skyjax.tonemap(rgb, exposure=args.exposure, mask=mask))
    elapsed = time.perf_counter() - start
    print(f"wrote {args.output} and {png} ({rgb.shape[1]} x {rgb.shape[0]}, {len(wavelengths)} wavelengths, {elapsed:.1f} s)")
    return 0


BATCH_HELP = """Render many skies over a grid of sun elevations x azimuths into a folder: one EXR per
sky (as 'skyjax render' writes them), a manifest.json of what was made with which parameters and,
on request, a PNG contact sheet. Every file is written atomically; a rerun with the same settings
skips the skies already written (after reading each back), so an interrupted batch resumes where
it stopped."""


def _progress(done, total, new, start, width=30):
    """A progress bar; the rate counts only the skies computed in this run (``new``)."""
    elapsed = time.perf_counter() - start
    rate = f"{new / elapsed:.2f} skies/s" if new and elapsed > 0 else "starting"
    filled = int(width * done / total) if total else width
    sys.stderr.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} skies, {rate}")
    if done == total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def _write_json_atomic(path, payload):
    with atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            json.dump(payload, f, indent=1)


def _finished_sky(path, rows, cols, num_wavelengths):
    """None when ``path`` is a complete sky of the batch (readable, the right size and channels,
    finite), else why not."""
    if not os.path.isfile(path):
        return "missing"
    try:
        channels, _ = skyjax.read_exr(path)
    except Exception as e:  # OpenEXR raises several types for damaged files
        return f"unreadable ({_one_line(e)})"
    rgb, spectral = channels.get("RGB"), channels.get("spectral")
    if rgb is None or spectral is None or rgb.shape != (rows, cols, 3) or spectral.shape != (rows, cols, num_wavelengths):
        return "incomplete (channels or size differ)"
    if not (np.all(np.isfinite(rgb)) and np.all(np.isfinite(spectral))):
        return "damaged (non-finite values)"
    return None


def _remove_stale_temporaries(folder):
    """Remove the temporary files a killed run left in ``folder`` (atomic writes name them
    ``.tmp-*``); returns how many."""
    count = 0
    for name in os.listdir(folder):
        path = os.path.join(folder, name)
        if name.startswith(TEMPORARY_PREFIX) and os.path.isfile(path):
            with contextlib.suppress(OSError):
                os.remove(path)
                count += 1
    return count


def _settings_match(old, new):
    """Whether two manifests' settings describe the same skies (the rays' chunk size, set by the
    memory budget, does not change them)."""
    def key(settings):
        settings = json.loads(json.dumps(settings))
        if isinstance(settings, dict) and isinstance(settings.get("config"), dict):
            settings["config"].pop("ray_batch_size", None)
        return settings

    return key(old) == key(new)


def _batch(args) -> int:
    wavelengths = args.wavelengths if isinstance(args.wavelengths, tuple) else _wavelengths(args.wavelengths)
    elevations = args.sun_elevation if isinstance(args.sun_elevation, tuple) else _sun_range("--sun-elevation", -90, 90)(args.sun_elevation)
    azimuths = args.sun_azimuth if isinstance(args.sun_azimuth, tuple) else _sun_range("--sun-azimuth", -360, 360)(args.sun_azimuth)
    if os.path.exists(args.output) and not os.path.isdir(args.output):
        raise CommandLineError(f"--output {args.output} is a file; batch writes a folder")
    skies = [{"index": i, "file": f"sky_{i:05d}.exr", "sun_elevation_deg": el, "sun_azimuth_deg": az}
             for i, (el, az) in enumerate((el, az) for el in elevations for az in azimuths)]
    rows, cols = _image_size(args)
    folder = _writable_folder(args.output, "--output")
    config, dtype = _sky_config(args, -90.0 if args.projection == "equirectangular" else 0.0)
    config = _budgeted(config, args, len(wavelengths), dtype, parallel=args.batch_size)
    manifest_path = os.path.join(args.output, "manifest.json")
    old = None
    if os.path.exists(manifest_path):
        try:
            with open(manifest_path) as f:
                old = json.load(f)
        except (OSError, ValueError) as error:
            raise CommandLineError(f"cannot read {manifest_path}: {_one_line(error)}") from None
    with _dtype_scope(dtype):
        atmosphere = _atmosphere(args, wavelengths)
        settings = {
            "viewer_altitude_m": args.altitude, "aerosol_density": args.aerosol_density, "projection": args.projection,
            "width": args.width, "height": args.height, "wavelengths_nm": list(wavelengths), "method": args.method,
            "sun_disk": not args.no_sun_disk, "config": config.to_dict(), "atmosphere": atmosphere.to_dict(),
            "dtype": dtype,
        }
        settings = json.loads(json.dumps(settings))
        done = set()
        if old is not None:
            if not isinstance(old, dict) or not _settings_match(old.get("settings"), settings) or [
                {k: s.get(k) for k in ("index", "file", "sun_elevation_deg", "sun_azimuth_deg")} for s in old.get("skies", [])
            ] != skies:
                raise CommandLineError(f"--output {args.output!r} holds a batch made with other settings; "
                                       "choose another folder")
            for s in old["skies"]:
                if not s.get("done"):
                    continue
                problem = _finished_sky(os.path.join(args.output, s["file"]), rows, cols, len(wavelengths))
                if problem is None:
                    done.add(s["index"])
                else:
                    _say(f"skyjax batch: {s['file']} is {problem}; computing it again")
        todo = [s for s in skies if s["index"] not in done]
        _check_free_space(folder, "--output", len(todo) * _exr_bytes(rows, cols, len(wavelengths)))
        os.makedirs(args.output, exist_ok=True)
        stale = _remove_stale_temporaries(args.output)
        if stale:
            _say(f"skyjax batch: removed {stale} temporary file(s) left by an interrupted run")
        manifest = {"skyjax_version": skyjax.__version__, "settings": settings,
                    "skies": [{**s, "done": s["index"] in done} for s in skies]}
        _write_json_atomic(manifest_path, manifest)
        flags = {s["index"]: skyjax.twilight_flag(config.scattering, skyjax.sun_direction(s["sun_azimuth_deg"], s["sun_elevation_deg"]))
                 for s in skies}
        flagged = [s for s in skies if flags[s["index"]]]
        if flagged:
            lowest = min(flagged, key=lambda s: s["sun_elevation_deg"])
            _say(f"skyjax batch: warning: {len(flagged)} of {len(skies)} skies are flagged (accuracy_warning in their files); the "
                 f"lowest: {flags[lowest['index']]}")
        _say(f"skyjax batch: {len(skies)} skies ({len(done)} already written) -> {args.output}; compiling and computing ...")
        start = time.perf_counter()
        chunk = args.batch_size * max(1, len(importlib.import_module("jax").devices()))
        finished = len(done)
        _progress(finished, len(skies), 0, start)
        for offset in range(0, len(todo), chunk):
            part = todo[offset:offset + chunk]
            suns = np.stack([skyjax.sun_direction(s["sun_azimuth_deg"], s["sun_elevation_deg"]) for s in part])
            images = skyjax.render_batch(atmosphere, suns, config, projection=args.projection, width=args.width,
                                         height=args.height, altitude_m=args.altitude, method=args.method,
                                         sun_disk=not args.no_sun_disk, units="absolute", batch_size=args.batch_size)
            spectral = np.asarray(images.radiance, dtype=np.float32)
            rgb = np.asarray(skyjax.linear_srgb_from_spectrum(spectral, wavelengths))
            for s, sky_rgb, sky_spectral in zip(part, rgb, spectral):
                metadata = {"sun_azimuth_deg": s["sun_azimuth_deg"], "sun_elevation_deg": s["sun_elevation_deg"],
                            **{k: settings[k] for k in ("viewer_altitude_m", "projection", "atmosphere", "config", "dtype")},
                            "units": "W m^-2 sr^-1 nm^-1 (spectral); linear sRGB = CIE 1931 integral of the spectrum",
                            "skyjax_version": skyjax.__version__,
                            **({"accuracy_warning": flags[s["index"]]} if flags[s["index"]] else {})}
                skyjax.write_exr(os.path.join(args.output, s["file"]), sky_rgb, spectral=sky_spectral,
                                 wavelengths_nm=wavelengths, metadata=metadata, emissive_units=skyjax.EMISSIVE_UNITS)
                manifest["skies"][s["index"]]["done"] = True
                finished += 1
            _write_json_atomic(manifest_path, manifest)
            _progress(finished, len(skies), finished - len(done), start)
    if args.contact_sheet:
        _contact_sheet(args.output, manifest, args.exposure)
    print(f"wrote {len(todo)} skies to {args.output} ({time.perf_counter() - start:.1f} s)")
    return 0


def _contact_sheet(folder, manifest, exposure):
    """A grid of the batch's previews with one exposure for all, so brightness compares."""

    images = [skyjax.read_exr(os.path.join(folder, s["file"]))[0]["RGB"] for s in manifest["skies"]]
    count = len(images)
    cols = math.ceil(math.sqrt(count))
    rows = math.ceil(count / cols)
    h, w, _ = images[0].shape
    step = max(1, math.ceil(max(h, w) / 256))  # thumbnails at most 256 pixels wide
    thumbs = [img[::step, ::step] for img in images]
    th, tw, _ = thumbs[0].shape
    sheet = np.zeros((rows * (th + 2), cols * (tw + 2), 3), dtype=np.float32)
    for i, t in enumerate(thumbs):
        r, c = divmod(i, cols)
        sheet[r * (th + 2):r * (th + 2) + th, c * (tw + 2):c * (tw + 2) + tw] = t
    skyjax.write_png(os.path.join(folder, "contact_sheet.png"), skyjax.tonemap(sheet, exposure=exposure))


FIT_HELP = """Fit atmospheric parameters to a linear HDR sky image (OpenEXR, RGB or spectral channels).

An 8-bit PNG is display-referred (tone-mapped, gamma-encoded, clipped): it is refused unless
--linearize says how to make it linear ('srgb': undo the sRGB transfer function; clipped pixels
are left out). By default the fit uses the sky above the horizon, without the pixels within
--sun-exclusion of the sun; --mask chooses the pixels instead.

The model is the diffuse sky (the sun's disk is excluded with --sun-exclusion); an unknown exposure
and white balance (one scale per channel) are eliminated in closed form unless --exposure says
otherwise. For RGB images the model's spectrum is projected on linear sRGB with the CIE 1931
observer. Prints a results table and writes OUTPUT (JSON: fitted values, 1-sigma uncertainties,
correlations, solver result) and, beside it, the residual image (EXR, one channel per image
channel, and a PNG: red where the model is too bright, blue where too dark). Angles in degrees,
altitude in metres."""


def _camera(text):
    """``equirect``, ``fisheye`` or ``pinhole:FOV,YAW,PITCH,ROLL`` [deg]."""
    if text in ("equirect", "equirectangular"):
        return "equirectangular"
    if text == "fisheye":
        return "fisheye"
    if text.startswith("pinhole:"):
        try:
            fov, yaw, pitch, roll = (float(v) for v in text.split(":", 1)[1].split(","))
        except ValueError:
            fov = float("nan")
        if not (0.0 < fov < 180.0 and all(math.isfinite(v) for v in (yaw, pitch, roll))):
            raise argparse.ArgumentTypeError(
                f"--camera pinhole:FOV,YAW,PITCH,ROLL needs FOV in (0, 180) deg and finite angles [deg], got {text!r}")
        return ("pinhole", fov, yaw, pitch, roll)
    raise argparse.ArgumentTypeError(f"--camera must be 'equirect', 'fisheye' or 'pinhole:FOV,YAW,PITCH,ROLL', got {text!r}")


def _fit_names(text):

    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in skyjax.FIT_PARAMETERS]
    if not names or unknown:
        raise argparse.ArgumentTypeError(f"--fit must be a comma list of {', '.join(skyjax.FIT_PARAMETERS)}; got {text!r}")
    return tuple(names)


def _add_fit_parser(sub):
    p = sub.add_parser("fit", help="fit atmospheric parameters to an HDR sky image", description=FIT_HELP,
                       formatter_class=_Help)
    p.add_argument("image", help="linear HDR image (OpenEXR with R, G, B or spectral channels), or an 8-bit PNG "
                                 "with --linearize")
    p.add_argument("--linearize", choices=("srgb", "linear"), default=None,
                   help="how an 8-bit PNG IMAGE becomes linear: 'srgb' (undo the sRGB transfer function) or 'linear' "
                        "(its values are already proportional to radiance); required for a PNG")
    p.add_argument("--camera", type=_camera, default="equirectangular",
                   help="'equirect' (row 0 at the zenith, columns from north clockwise), 'fisheye' (equidistant, "
                        "zenith at the centre, north up) or 'pinhole:FOV,YAW,PITCH,ROLL' [deg]")
    p.add_argument("--sun-elevation", type=_range_type("--sun-elevation", -90.0, 90.0), required=True,
                   help="sun elevation above the horizon [deg], in [-90, 90]")
    p.add_argument("--sun-azimuth", type=_range_type("--sun-azimuth", -360.0, 360.0), required=True,
                   help="sun azimuth, clockwise from north in the camera's frame [deg], in [-360, 360]")
    p.add_argument("--mask", default=None,
                   help="mask image (PNG or EXR, nonzero = valid sky) of the image's size; default: the pixels "
                        "above the horizon with finite positive values")
    p.add_argument("--fit", type=_fit_names, default=("aod_550", "mie_g"),
                   help="parameters to fit (comma list; default: aod_550,mie_g, the aerosol column and its phase "
                        "asymmetry: a sky seen from the ground fixes the column, not aerosol_density and "
                        "mie_scale_height_m apart)")
    p.add_argument("--downsample", type=_range_type("--downsample", 1, 64, int), default=1,
                   help="average blocks of N x N pixels first (a pixel is kept when its whole block is valid), in [1, 64]")
    p.add_argument("--sun-exclusion", type=_range_type("--sun-exclusion", 0.0, 90.0), default=5.0,
                   help="leave out pixels within this angle of the sun (disk and flare) [deg], in [0, 90]")
    p.add_argument("--altitude", type=_range_type("--altitude", 0.0, 1.0e8), default=10.0,
                   help="viewer altitude above the ground [m], in [0, 1e8]")
    p.add_argument("--aerosol-density", type=_range_type("--aerosol-density", 0.0, 1000.0, low_open=True), default=1.0,
                   help="start (or fixed) aerosol density multiplier, in (0, 1000]")
    p.add_argument("--mie-scale-height", type=_range_type("--mie-scale-height", 1.0, 1.0e5), default=1200.0,
                   help="start (or fixed) aerosol scale height [m], in [1, 1e5]")
    p.add_argument("--mie-g", type=_range_type("--mie-g", -0.99, 0.99), default=0.8,
                   help="start (or fixed) aerosol asymmetry g, in [-0.99, 0.99]")
    p.add_argument("--ground-albedo", type=_range_type("--ground-albedo", 0.001, 0.999), default=0.1,
                   help="start (or fixed) ground albedo, in [0.001, 0.999]")
    p.add_argument("--wavelengths", type=_wavelengths, default="rgb",
                   help="model wavelengths: 'rgb' (680, 550, 440 nm), 'spectral:N' or a comma list [nm]")
    _add_config_options(p, shells=24, method="ordinates")
    p.add_argument("--exposure", choices=("per_channel", "common", "none"), default="per_channel",
                   help="unknown scale: per channel (exposure and white balance), common, or none (absolute data)")
    p.add_argument("--residual", choices=("log", "linear"), default="log",
                   help="'log': relative errors at every brightness; 'linear': (model - data) / channel RMS")
    p.add_argument("--huber", type=_range_type("--huber", 0.0, 1.0e6, low_open=True), default=None,
                   help="Huber loss threshold (robust to outliers), in units of the residual, in (0, 1e6]")
    p.add_argument("--solver", choices=("levenberg_marquardt", "gauss_newton", "dogleg"), default="levenberg_marquardt")
    p.add_argument("--model", choices=("rays", "map"), default="rays",
                   help="'rays': every pixel's own ray (exact); 'map': the sky map of --map-size over the sky dome, "
                        "interpolated at the pixels (fast; pixels below the horizon need --model rays)")
    p.add_argument("--map-size", type=_map_size, default=(48, 96),
                   help="sky map rows x columns for --model map")
    p.add_argument("--max-steps", type=_range_type("--max-steps", 1, 10000, int), default=64,
                   help="most solver steps, in [1, 10000]")
    p.add_argument("--verbose", action="store_true", help="print the loss at every solver step")
    p.add_argument("--output", "-o", default="fit.json", help="output JSON path; the residual EXR and PNG go beside it")


DISPLAY_REFERRED = (".jpg", ".jpeg", ".tif", ".tiff", ".webp", ".bmp", ".gif")


def _linear_from_png(pixels, linearize):
    """Linear values of 8-bit PNG pixels, with the clipped ones (0 or 255 in any channel) set to
    NaN, so that they are left out of the fit (their true radiance is unknown)."""
    values = pixels.astype(np.float64) / 255.0
    if linearize == "srgb":  # the inverse of the sRGB transfer function (IEC 61966-2-1)
        values = np.where(values <= 0.04045, values / 12.92, ((values + 0.055) / 1.055) ** 2.4)
    clipped = np.any((pixels == 0) | (pixels == 255), axis=-1)
    return np.where(clipped[..., None], np.nan, values)


def _read_image(path, what, linearize=None):
    if not os.path.isfile(path):
        raise ValueError(f"{what} not found: {path}")
    if path.lower().endswith(DISPLAY_REFERRED):
        raise ValueError(f"{what} {path} is a display-referred image; fit reads linear OpenEXR (or an 8-bit PNG with "
                         "--linearize): convert it to linear EXR first")
    if path.lower().endswith(".png"):
        try:
            pixels = skyjax.read_png(path)
        except (ValueError, OSError, EOFError) as error:
            raise ValueError(f"cannot read {what} {path}: {_one_line(error)}") from None
        if what == "--mask":
            return pixels.astype(np.float64), None
        if linearize is None:
            raise ValueError(f"{what} {path} is an 8-bit PNG, display-referred (tone-mapped, gamma-encoded): give "
                             "--linearize srgb to undo the sRGB encoding (or --linearize linear if its values are "
                             "linear), or fit a linear EXR")
        pixels = pixels[..., :3] if pixels.shape[-1] >= 3 else pixels[..., :1]
        return _linear_from_png(pixels, linearize), None
    try:
        channels, _ = skyjax.read_exr(path)
    except Exception as error:  # OpenEXR raises several types for unreadable files
        raise ValueError(f"cannot read {what} {path}: {error}") from None
    if "spectral" in channels:
        return channels["spectral"].astype(np.float64), channels["wavelengths_nm"]
    if "RGB" in channels:
        return channels["RGB"].astype(np.float64), None
    first = sorted(channels)[0]
    return channels[first][..., None].astype(np.float64), None


def downsample(image, valid, factor):
    """Block means of ``factor x factor`` pixels ``[rows / f, cols / f, C]``; a block is valid when
    all its pixels are (rows and columns beyond a whole block are dropped)."""
    if factor == 1:
        return image, valid
    rows, cols = image.shape[0] // factor, image.shape[1] // factor
    blocks = image[: rows * factor, : cols * factor].reshape(rows, factor, cols, factor, -1)
    ok = valid[: rows * factor, : cols * factor].reshape(rows, factor, cols, factor).all(axis=(1, 3))
    mean = np.where(ok[..., None], np.nan_to_num(blocks).mean(axis=(1, 3)), 0.0)
    return mean, ok


def _residual_preview(residuals, mask, rms):
    """8-bit diverging map of the channel-mean residual: red model too bright, blue too dark, grey
    masked; full colour at 3 x the RMS residual."""
    mean = residuals.mean(axis=-1)
    t = np.clip(mean / (3.0 * max(rms, 1e-12)), -1.0, 1.0)
    white = np.ones(mean.shape + (3,))
    red, blue = np.array([0.85, 0.1, 0.1]), np.array([0.1, 0.2, 0.85])
    img = np.where(t[..., None] > 0, white + t[..., None] * (red - white), white - t[..., None] * (blue - white))
    img = np.where(mask[..., None], img, 0.35)
    return np.round(img * 255).astype(np.uint8)


def _fit(args) -> int:
    _check_suffix(args.output, ".json", "--output")
    base = os.path.splitext(args.output)[0]
    outputs = [args.output, base + "_residual.exr", base + "_residual.png"]
    try:
        image, image_wavelengths = _read_image(args.image, "IMAGE", args.linearize)
        _check_output_files(outputs, "--output", image.shape[0] * image.shape[1] * 16 + 1_000_000)
        valid = np.all(np.isfinite(image) & (image > 0), axis=-1)
        if args.mask is not None:
            mask_image, _ = _read_image(args.mask, "--mask")
            if mask_image.shape[:2] != image.shape[:2]:
                raise ValueError(f"--mask is {mask_image.shape[1]} x {mask_image.shape[0]} pixels but IMAGE is "
                                 f"{image.shape[1]} x {image.shape[0]}")
            valid &= np.any(np.nan_to_num(mask_image) != 0, axis=-1)
        image, valid = downsample(image, valid, args.downsample)
        rows, cols = image.shape[:2]
        if isinstance(args.camera, tuple):
            _, fov, yaw, pitch, roll = args.camera
            camera = skyjax.PinholeCamera(fov_deg=fov, yaw_deg=yaw, pitch_deg=pitch, roll_deg=roll, width=cols, height=rows)
        else:
            camera = args.camera
        views, camera_mask = skyjax.camera_directions(camera, rows, cols)
    except ValueError as error:
        raise CommandLineError(_one_line(error)) from None
    sun = skyjax.sun_direction(args.sun_azimuth, args.sun_elevation)
    if args.mask is None:
        valid &= views[..., 2] > 0.0  # the sky above the horizon: the ground is not the model's
    if args.sun_exclusion > 0:
        valid &= views @ np.asarray(sun, dtype=np.float64) < math.cos(math.radians(args.sun_exclusion))
    valid &= camera_mask
    wavelengths = args.wavelengths if isinstance(args.wavelengths, tuple) else _wavelengths(args.wavelengths)
    if image_wavelengths is not None:
        wavelengths, matrix, units = tuple(float(w) for w in image_wavelengths), None, "absolute"
    else:
        matrix, units = skyjax.spectrum_to_linear_srgb_matrix(wavelengths), "absolute"
    if not valid.any():
        raise CommandLineError("no valid pixel to fit: every pixel is masked, clipped, below the horizon or near the sun")
    config, dtype = _base_config(args, 24, skyjax.DiscreteOrdinates())
    if args.model == "map":
        if np.any(valid & (views[..., 2] < 0.0)):
            raise CommandLineError("--model map covers the sky above the horizon; the mask holds pixels below it "
                                   "(use --model rays)")
        config = config.replace(map_shape=args.map_size, elevation_range_deg=(0.0, 90.0))
    config = _budgeted(config, args, len(wavelengths), dtype, parallel=FIT_RAY_COPIES * (len(args.fit) + 2))
    with _dtype_scope(dtype):
        atmosphere = _atmosphere(args, wavelengths, mie_scale_height_m=args.mie_scale_height, mie_g=args.mie_g)
        flag = skyjax.twilight_flag(config.scattering, sun)
        if flag:
            _say(f"skyjax fit: warning: {flag}")
        _say(f"skyjax fit: {cols} x {rows} pixels ({int(valid.sum())} valid), fitting {', '.join(args.fit)}; "
             "compiling and solving ...")
        try:
            result = skyjax.fit(atmosphere, sun, views, image, config, parameters=args.fit, mask=valid,
                                altitude_m=args.altitude, units=units, channel_matrix=matrix, exposure=args.exposure,
                                residual=args.residual, huber_delta=args.huber, solver=args.solver,
                                max_steps=args.max_steps, verbose=args.verbose, model=args.model)
        except ValueError as error:
            raise CommandLineError(_one_line(error)) from None
    print(result.table())
    payload = {
        "image": os.path.abspath(args.image), "mask": args.mask and os.path.abspath(args.mask),
        "camera": args.camera if isinstance(args.camera, str) else list(args.camera),
        "pixels": [rows, cols], "downsample": args.downsample, "sun_azimuth_deg": args.sun_azimuth,
        "sun_elevation_deg": args.sun_elevation, "sun_exclusion_deg": args.sun_exclusion,
        "viewer_altitude_m": args.altitude, "wavelengths_nm": list(wavelengths), "residual": args.residual,
        "huber_delta": args.huber, "exposure": args.exposure, "solver": args.solver, "linearize": args.linearize,
        "model": args.model,
        "config": config.to_dict(), "dtype": dtype, "result": result.to_dict(),
        "fitted_atmosphere": result.atmosphere.to_dict(), "skyjax_version": skyjax.__version__,
        **({"accuracy_warning": flag} if flag else {}),
    }
    residuals = np.where(result.mask, result.residuals, 0.0)
    channels = residuals.shape[-1]
    rgb = residuals if channels == 3 else np.repeat(residuals.mean(axis=-1, keepdims=True), 3, axis=-1)
    with atomic_paths(outputs) as (json_tmp, exr_tmp, png_tmp):
        skyjax.write_exr(exr_tmp, rgb, metadata={"what": f"fit residuals ({args.residual}) per channel", "rms": result.rms})
        skyjax.write_png(png_tmp, _residual_preview(residuals, result.mask.any(axis=-1), result.rms))
        _write_json_atomic(json_tmp, payload)
    print(f"wrote {args.output}, {base}_residual.exr and {base}_residual.png")
    if result.undetermined:
        _say(f"skyjax fit: the data do not determine {', '.join(result.undetermined)}: fix it (leave it out of --fit) "
             "or add data")
    return 0 if result.determined else 1


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    _quiet_native_logs()
    commands = {"render": _render, "batch": _batch, "fit": _fit, "plan": _plan}
    try:
        # Compiled programs persist across runs (docs/cli.md; SKYJAX_CACHE_DIR="" turns it off).
        skyjax.enable_compilation_cache()
        with _interrupts_recorded(), warnings.catch_warnings():
            # A command says what it cannot vouch for in one line of its own (and in its files).
            warnings.simplefilter("ignore", skyjax.AccuracyWarning)
            return commands[args.command](args)
    except CommandLineError as e:
        print(f"skyjax {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\nskyjax {args.command}: interrupted; no partial file was left", file=sys.stderr)
        return 130
    except Exception as e:  # a failure during the work: one line, no traceback
        if os.environ.get(DEBUG_ENV):
            raise
        print(f"skyjax {args.command}: error: {_one_line(e)} ({type(e).__name__}; {DEBUG_ENV}=1 shows the traceback)",
              file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

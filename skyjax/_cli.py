"""The ``skyjax`` command line: ``skyjax render`` writes a sky as EXR (linear) and PNG (preview)."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

# The package's names load on first use (skyjax/__init__.py), so that --help and argument errors
# come before JAX is imported.
import skyjax

from ._files import atomic_path

RENDER_HELP = """Render a clear sky and write it as OpenEXR (linear, absolute units) and PNG.

Angles are in degrees, altitude in metres, wavelengths in nm. The EXR holds linear sRGB
(R, G, B, from the spectrum with the CIE 1931 observer, in W m^-2 sr^-1 x nm) and the
spectral radiance [W m^-2 sr^-1 nm^-1] in spectral-layout channels; its header carries the
sun position, atmosphere and configuration."""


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


# The names of SkyConfig.preset (skyjax._config.PRESETS; tests/test_cli.py checks they agree), here
# so that --help needs no JAX.
PRESET_NAMES = ("draft", "fast", "high", "reference")


class CommandLineError(Exception):
    """A bad argument found after parsing: printed as one line, exit code 2."""


def _add_config_options(p, shells):
    group = p.add_mutually_exclusive_group()
    group.add_argument("--preset", choices=PRESET_NAMES, default=None,
                       help="a quality preset of skyjax.SkyConfig.preset (docs/accuracy.md#quality-presets) instead of "
                            "the default configuration")
    group.add_argument("--config", metavar="FILE", default=None,
                       help="a configuration as JSON: what 'skyjax plan --write FILE' or SkyConfig.to_dict() writes")
    p.add_argument("--shells", type=_range_type("--shells", 2, 10000, int), default=None,
                   help=f"number of sampling shells, in [2, 10000] (default: {shells}, or the preset's or file's)")
    p.add_argument("--multiple-scattering", choices=("isotropic", "none"), default=None,
                   help="'isotropic': all orders >= 2 from an isotropic multiple-scattering table, with ground "
                        "reflection; 'none': single scattering over a black ground (default: isotropic, or the "
                        "preset's or file's method)")


def _base_config(args, shells):
    """The configuration of --config, --preset or the command line's default, with --shells and
    --multiple-scattering applied when given."""
    if args.config is not None:
        try:
            with open(args.config) as f:
                fields = json.load(f)
            if isinstance(fields, dict) and isinstance(fields.get("config"), dict):
                fields = fields["config"]  # a plan, or a file header
            if not isinstance(fields, dict):
                raise ValueError("the file holds no configuration object")
            config = skyjax.SkyConfig.from_dict(fields)
        except (OSError, ValueError, TypeError) as e:
            raise CommandLineError(f"--config {args.config}: {e}") from None
    elif args.preset is not None:
        config = skyjax.SkyConfig.preset(args.preset)
    else:
        config = skyjax.SkyConfig(shell_count=shells, scattering=skyjax.IsotropicMultiple())
    if args.shells is not None:
        config = config.replace(shell_count=args.shells)
    if args.multiple_scattering is not None:
        config = config.replace(scattering=_method(args.multiple_scattering))
    return config


def _add_sky_options(p, method_default):
    p.add_argument("--altitude", type=_range_type("--altitude", 0.0, 1.0e8), default=10.0,
                   help="viewer altitude above the ground [m], in [0, 1e8]")
    p.add_argument("--aerosol-density", type=_range_type("--aerosol-density", 0.0, 1000.0), default=1.0,
                   help="aerosol density multiplier (1 = default Earth aerosol), in [0, 1000]")
    p.add_argument("--projection", choices=("equirectangular", "fisheye"), default="equirectangular",
                   help="image projection")
    p.add_argument("--width", type=_range_type("--width", 1, 16384, int), default=512,
                   help="image width [pixels] (equirectangular), in [1, 16384]")
    p.add_argument("--height", type=_range_type("--height", 1, 8192, int), default=256,
                   help="image height [pixels] (fisheye images are height x height), in [1, 8192]")
    p.add_argument("--wavelengths", type=_wavelengths, default="rgb",
                   help="'rgb' (680, 550, 440 nm), 'spectral:N' (N samples in 380-780 nm) or a comma list [nm]")
    _add_config_options(p, shells=40)
    p.add_argument("--ground-albedo", type=_range_type("--ground-albedo", 0.0, 1.0), default=0.1,
                   help="Lambertian ground albedo (with --multiple-scattering isotropic), in [0, 1]")
    p.add_argument("--method", choices=("pixel", "map"), default=method_default,
                   help="'pixel': one ray per pixel; 'map': interpolate the sky map (--map-size)")
    p.add_argument("--map-size", type=_map_size, default=(64, 128),
                   help="sky map rows x columns for --method map (rows spread over the image's elevations)")
    p.add_argument("--no-sun-disk", action="store_true", help="do not draw the sun's disk")
    p.add_argument("--exposure", type=_range_type("--exposure", 0.0, 1.0e12, low_open=True), default=None,
                   help="PNG exposure multiplier on linear sRGB (default: automatic)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="skyjax", description="Physically based clear skies (JAX).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    render = sub.add_parser("render", help="render one sky to EXR and PNG", description=RENDER_HELP,
                            formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    render.add_argument("--sun-elevation", type=_range_type("--sun-elevation", -90.0, 90.0), default=20.0,
                        help="sun elevation above the horizon [deg], in [-90, 90]")
    render.add_argument("--sun-azimuth", type=_range_type("--sun-azimuth", -360.0, 360.0), default=180.0,
                        help="sun azimuth, clockwise from north [deg], in [-360, 360]")
    _add_sky_options(render, "pixel")
    render.add_argument("--output", "-o", default="sky.exr", help="output EXR path; the PNG is written beside it")

    batch = sub.add_parser("batch", help="render many skies over sun angles into a folder", description=BATCH_HELP,
                           formatter_class=argparse.ArgumentDefaultsHelpFormatter)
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
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--target", type=_range_type("--target", 0.0, 1.0, low_open=True), default=0.1,
                   help="relative radiance error to meet, in (0, 1]")
    p.add_argument("--metric", choices=("median", "p95", "max"), default="p95",
                   help="statistic of the error over the sky that must meet --target")
    p.add_argument("--sun-elevation", type=_pair("--sun-elevation", -90.0, 90.0), default="0:90",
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

    try:
        scene = skyjax.Scene(sun_elevation_deg_range=args.sun_elevation, aerosol_density_range=args.aerosol_density,
                             viewer_altitude_m=args.altitude, wavelengths_nm=args.wavelengths,
                             ground_albedo_max=args.ground_albedo)
        p = skyjax.plan(min(args.target, 0.999), scene, metric=args.metric, calls=args.calls)
    except ValueError as e:
        print(f"skyjax plan: {e}", file=sys.stderr)
        return 1
    print(skyjax.describe_plan(p))
    print(f"config: {p.config.spelling()}" + ("  # float64: enable jax_enable_x64" if p.dtype == "float64" else ""))
    if args.write is not None:
        _write_json_atomic(args.write, {"config": p.config.to_dict(), "dtype": p.dtype, "target": args.target,
                                        "metric": args.metric, "candidate": p.name,
                                        "predicted_error": p.predicted_error})
        print(f"wrote {args.write}")
    return 0


def _sky_config(args, projection_low_deg) -> "skyjax.SkyConfig":

    return _base_config(args, 40).replace(map_shape=args.map_size, elevation_range_deg=(projection_low_deg, 90.0))


def _method(multiple_scattering: str):

    return skyjax.IsotropicMultiple() if multiple_scattering == "isotropic" else skyjax.SingleScattering()


def _render(args) -> int:

    if not args.output.lower().endswith(".exr"):
        print(f"skyjax render: error: --output must end in .exr, got {args.output!r}", file=sys.stderr)
        return 2
    wavelengths = args.wavelengths if isinstance(args.wavelengths, tuple) else _wavelengths(args.wavelengths)
    start = time.perf_counter()
    size = f"{args.height} x {args.height}" if args.projection == "fisheye" else f"{args.width} x {args.height}"
    print(f"skyjax render: {args.projection} {size}, {len(wavelengths)} wavelengths, "
          f"sun at {args.sun_elevation:g} deg elevation, {args.sun_azimuth:g} deg azimuth ...", file=sys.stderr, flush=True)
    atmosphere = skyjax.Atmosphere.earth(wavelengths, aerosol_density=args.aerosol_density, ground_albedo=args.ground_albedo)
    config = _sky_config(args, -90.0 if args.projection == "equirectangular" else 0.0)
    sun = skyjax.sun_direction(args.sun_azimuth, args.sun_elevation)
    image = skyjax.render_image(
        atmosphere, sun, config, projection=args.projection, width=args.width, height=args.height,
        altitude_m=args.altitude, method=args.method, sun_disk=not args.no_sun_disk, units="absolute",
    )
    spectral = np.asarray(image.radiance)
    print(f"skyjax render: computed in {time.perf_counter() - start:.1f} s (compilation included); writing", file=sys.stderr, flush=True)
    rgb = np.asarray(skyjax.linear_srgb_from_spectrum(spectral, wavelengths))
    metadata = {
        "sun_azimuth_deg": args.sun_azimuth,
        "sun_elevation_deg": args.sun_elevation,
        "viewer_altitude_m": args.altitude,
        "projection": args.projection,
        "units": "W m^-2 sr^-1 nm^-1 (spectral); linear sRGB = CIE 1931 integral of the spectrum",
        "atmosphere": atmosphere.to_dict(),
        "config": config.to_dict(),
        "skyjax_version": skyjax.__version__,
    }
    skyjax.write_exr(args.output, rgb, spectral=spectral, wavelengths_nm=wavelengths, metadata=metadata)
    png = os.path.splitext(args.output)[0] + ".png"
    skyjax.write_png(png, skyjax.tonemap(rgb, exposure=args.exposure, mask=np.asarray(image.mask)))
    elapsed = time.perf_counter() - start
    print(f"wrote {args.output} and {png} ({rgb.shape[1]} x {rgb.shape[0]}, {len(wavelengths)} wavelengths, {elapsed:.1f} s)")
    return 0


BATCH_HELP = """Render many skies over a grid of sun elevations x azimuths into a folder: one EXR per
sky (as 'skyjax render' writes them), a manifest.json of what was made with which parameters and,
on request, a PNG contact sheet. Every file is written atomically; a rerun with the same settings
skips the skies already written, so an interrupted batch resumes where it stopped."""


def _progress(done, total, start, width=30):
    rate = done / max(time.perf_counter() - start, 1e-9)
    filled = int(width * done / total) if total else width
    sys.stderr.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} skies, {rate:.2f} skies/s")
    if done == total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def _write_json_atomic(path, payload):

    with atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            json.dump(payload, f, indent=1)


def _batch(args) -> int:


    wavelengths = args.wavelengths if isinstance(args.wavelengths, tuple) else _wavelengths(args.wavelengths)
    elevations = args.sun_elevation if isinstance(args.sun_elevation, tuple) else _sun_range("--sun-elevation", -90, 90)(args.sun_elevation)
    azimuths = args.sun_azimuth if isinstance(args.sun_azimuth, tuple) else _sun_range("--sun-azimuth", -360, 360)(args.sun_azimuth)
    atmosphere = skyjax.Atmosphere.earth(wavelengths, aerosol_density=args.aerosol_density, ground_albedo=args.ground_albedo)
    config = _sky_config(args, -90.0 if args.projection == "equirectangular" else 0.0)
    settings = {
        "viewer_altitude_m": args.altitude, "aerosol_density": args.aerosol_density, "projection": args.projection,
        "width": args.width, "height": args.height, "wavelengths_nm": list(wavelengths), "method": args.method,
        "sun_disk": not args.no_sun_disk, "config": config.to_dict(), "atmosphere": atmosphere.to_dict(),
    }
    settings = json.loads(json.dumps(settings))
    skies = [{"index": i, "file": f"sky_{i:05d}.exr", "sun_elevation_deg": el, "sun_azimuth_deg": az}
             for i, (el, az) in enumerate((el, az) for el in elevations for az in azimuths)]
    os.makedirs(args.output, exist_ok=True)
    manifest_path = os.path.join(args.output, "manifest.json")
    done = set()
    if os.path.exists(manifest_path):
        try:
            with open(manifest_path) as f:
                old = json.load(f)
        except (OSError, ValueError) as error:
            print(f"skyjax batch: error: cannot read {manifest_path}: {error}", file=sys.stderr)
            return 2
        if old.get("settings") != settings or [
            {k: s[k] for k in ("index", "file", "sun_elevation_deg", "sun_azimuth_deg")} for s in old.get("skies", [])
        ] != skies:
            print(f"skyjax batch: error: --output {args.output!r} holds a batch made with other settings; "
                  "choose another folder", file=sys.stderr)
            return 2
        done = {s["index"] for s in old["skies"] if s.get("done") and os.path.isfile(os.path.join(args.output, s["file"]))}
    manifest = {"skyjax_version": skyjax.__version__, "settings": settings,
                "skies": [{**s, "done": s["index"] in done} for s in skies]}
    _write_json_atomic(manifest_path, manifest)
    todo = [s for s in skies if s["index"] not in done]
    print(f"skyjax batch: {len(skies)} skies ({len(done)} already written) -> {args.output}", file=sys.stderr, flush=True)
    start = time.perf_counter()
    chunk = args.batch_size * max(1, len(__import__("jax").devices()))
    finished = len(done)
    _progress(finished, len(skies), start)
    for offset in range(0, len(todo), chunk):
        part = todo[offset:offset + chunk]
        suns = np.stack([skyjax.sun_direction(s["sun_azimuth_deg"], s["sun_elevation_deg"]) for s in part])
        images = skyjax.render_batch(atmosphere, suns, config, projection=args.projection, width=args.width,
                                     height=args.height, altitude_m=args.altitude, method=args.method,
                                     sun_disk=not args.no_sun_disk, units="absolute", batch_size=args.batch_size)
        spectral = np.asarray(images.radiance)
        rgb = np.asarray(skyjax.linear_srgb_from_spectrum(spectral, wavelengths))
        for s, sky_rgb, sky_spectral in zip(part, rgb, spectral):
            metadata = {"sun_azimuth_deg": s["sun_azimuth_deg"], "sun_elevation_deg": s["sun_elevation_deg"],
                        **{k: settings[k] for k in ("viewer_altitude_m", "projection", "atmosphere", "config")},
                        "units": "W m^-2 sr^-1 nm^-1 (spectral); linear sRGB = CIE 1931 integral of the spectrum",
                        "skyjax_version": skyjax.__version__}
            skyjax.write_exr(os.path.join(args.output, s["file"]), sky_rgb, spectral=sky_spectral,
                             wavelengths_nm=wavelengths, metadata=metadata)
            manifest["skies"][s["index"]]["done"] = True
            finished += 1
        _write_json_atomic(manifest_path, manifest)
        _progress(finished, len(skies), start)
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
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("image", help="linear HDR image (OpenEXR with R, G, B or spectral channels)")
    p.add_argument("--camera", type=_camera, default="equirectangular",
                   help="'equirect' (row 0 at the zenith, columns from north clockwise), 'fisheye' (equidistant, "
                        "zenith at the centre, north up) or 'pinhole:FOV,YAW,PITCH,ROLL' [deg]")
    p.add_argument("--sun-elevation", type=_range_type("--sun-elevation", -90.0, 90.0), required=True,
                   help="sun elevation above the horizon [deg], in [-90, 90]")
    p.add_argument("--sun-azimuth", type=_range_type("--sun-azimuth", -360.0, 360.0), required=True,
                   help="sun azimuth, clockwise from north in the camera's frame [deg], in [-360, 360]")
    p.add_argument("--mask", default=None,
                   help="mask image (PNG or EXR, nonzero = valid sky) of the image's size; default: every pixel with "
                        "finite positive values")
    p.add_argument("--fit", type=_fit_names, default=("aerosol_density", "mie_scale_height_m"),
                   help="parameters to fit (comma list)")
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
    _add_config_options(p, shells=24)
    p.add_argument("--exposure", choices=("per_channel", "common", "none"), default="per_channel",
                   help="unknown scale: per channel (exposure and white balance), common, or none (absolute data)")
    p.add_argument("--residual", choices=("log", "linear"), default="log",
                   help="'log': relative errors at every brightness; 'linear': (model - data) / channel RMS")
    p.add_argument("--huber", type=_range_type("--huber", 0.0, 1.0e6, low_open=True), default=None,
                   help="Huber loss threshold (robust to outliers), in units of the residual, in (0, 1e6]")
    p.add_argument("--solver", choices=("levenberg_marquardt", "gauss_newton", "dogleg"), default="levenberg_marquardt")
    p.add_argument("--max-steps", type=_range_type("--max-steps", 1, 10000, int), default=64,
                   help="most solver steps, in [1, 10000]")
    p.add_argument("--verbose", action="store_true", help="print the loss at every solver step")
    p.add_argument("--output", "-o", default="fit.json", help="output JSON path; the residual EXR and PNG go beside it")


def _read_image(path, what):

    if not os.path.isfile(path):
        raise ValueError(f"{what} not found: {path}")
    if path.lower().endswith(".png"):
        return skyjax.read_png(path).astype(np.float64), None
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


    if not args.output.lower().endswith(".json"):
        print(f"skyjax fit: error: --output must end in .json, got {args.output!r}", file=sys.stderr)
        return 2
    try:
        image, image_wavelengths = _read_image(args.image, "IMAGE")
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
        print(f"skyjax fit: error: {error}", file=sys.stderr)
        return 2
    sun = skyjax.sun_direction(args.sun_azimuth, args.sun_elevation)
    if args.sun_exclusion > 0:
        valid &= views @ np.asarray(sun, dtype=np.float64) < math.cos(math.radians(args.sun_exclusion))
    valid &= camera_mask
    wavelengths = args.wavelengths if isinstance(args.wavelengths, tuple) else _wavelengths(args.wavelengths)
    if image_wavelengths is not None:
        wavelengths, matrix, units = tuple(float(w) for w in image_wavelengths), None, "absolute"
    else:
        matrix, units = skyjax.spectrum_to_linear_srgb_matrix(wavelengths), "absolute"
    atmosphere = skyjax.Atmosphere.earth(wavelengths, aerosol_density=args.aerosol_density,
                                         mie_scale_height_m=args.mie_scale_height, mie_g=args.mie_g,
                                         ground_albedo=args.ground_albedo)
    config = _base_config(args, 24)
    print(f"skyjax fit: {cols} x {rows} pixels ({int(valid.sum())} valid), fitting {', '.join(args.fit)} ...",
          file=sys.stderr, flush=True)
    try:
        result = skyjax.fit(atmosphere, sun, views, image, config, parameters=args.fit, mask=valid,
                            altitude_m=args.altitude, units=units, channel_matrix=matrix, exposure=args.exposure,
                            residual=args.residual, huber_delta=args.huber, solver=args.solver,
                            max_steps=args.max_steps, verbose=args.verbose)
    except ValueError as error:
        print(f"skyjax fit: error: {error}", file=sys.stderr)
        return 2
    print(result.table())
    base = os.path.splitext(args.output)[0]
    payload = {
        "image": os.path.abspath(args.image), "mask": args.mask and os.path.abspath(args.mask),
        "camera": args.camera if isinstance(args.camera, str) else list(args.camera),
        "pixels": [rows, cols], "downsample": args.downsample, "sun_azimuth_deg": args.sun_azimuth,
        "sun_elevation_deg": args.sun_elevation, "sun_exclusion_deg": args.sun_exclusion,
        "viewer_altitude_m": args.altitude, "wavelengths_nm": list(wavelengths), "residual": args.residual,
        "huber_delta": args.huber, "exposure": args.exposure, "solver": args.solver,
        "config": config.to_dict(), "result": result.to_dict(),
        "fitted_atmosphere": result.atmosphere.to_dict(), "skyjax_version": skyjax.__version__,
    }
    residuals = np.where(result.mask, result.residuals, 0.0)
    channels = residuals.shape[-1]
    rgb = residuals if channels == 3 else np.repeat(residuals.mean(axis=-1, keepdims=True), 3, axis=-1)
    skyjax.write_exr(base + "_residual.exr", rgb, metadata={"what": f"fit residuals ({args.residual}) per channel",
                                                             "rms": result.rms})
    skyjax.write_png(base + "_residual.png", _residual_preview(residuals, result.mask.any(axis=-1), result.rms))
    _write_json_atomic(args.output, payload)
    print(f"wrote {args.output}, {base}_residual.exr and {base}_residual.png")
    return 0 if result.converged else 1


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    # Compiled programs persist across runs (docs/cli.md; SKYJAX_CACHE_DIR="" turns it off).
    skyjax.enable_compilation_cache()
    commands = {"render": _render, "batch": _batch, "fit": _fit, "plan": _plan}
    try:
        return commands[args.command](args)
    except CommandLineError as e:
        print(f"skyjax {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

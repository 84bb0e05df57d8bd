"""The ``skyjax`` command line: ``skyjax render`` writes a sky as EXR (linear) and PNG (preview)."""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="skyjax", description="Physically based clear skies (JAX).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    render = sub.add_parser("render", help="render one sky to EXR and PNG", description=RENDER_HELP,
                            formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    render.add_argument("--sun-elevation", type=_range_type("--sun-elevation", -90.0, 90.0), default=20.0,
                        help="sun elevation above the horizon [deg], in [-90, 90]")
    render.add_argument("--sun-azimuth", type=_range_type("--sun-azimuth", -360.0, 360.0), default=180.0,
                        help="sun azimuth, clockwise from north [deg], in [-360, 360]")
    render.add_argument("--altitude", type=_range_type("--altitude", 0.0, 1.0e8), default=10.0,
                        help="viewer altitude above the ground [m], in [0, 1e8]")
    render.add_argument("--aerosol-density", type=_range_type("--aerosol-density", 0.0, 1000.0), default=1.0,
                        help="aerosol density multiplier (1 = default Earth aerosol), in [0, 1000]")
    render.add_argument("--projection", choices=("equirectangular", "fisheye"), default="equirectangular",
                        help="image projection")
    render.add_argument("--width", type=_range_type("--width", 1, 16384, int), default=512,
                        help="image width [pixels] (equirectangular), in [1, 16384]")
    render.add_argument("--height", type=_range_type("--height", 1, 8192, int), default=256,
                        help="image height [pixels] (fisheye images are height x height), in [1, 8192]")
    render.add_argument("--wavelengths", type=_wavelengths, default="rgb",
                        help="'rgb' (680, 550, 440 nm), 'spectral:N' (N samples in 380-780 nm) or a comma list [nm]")
    render.add_argument("--shells", type=_range_type("--shells", 2, 10000, int), default=40,
                        help="number of sampling shells, in [2, 10000]")
    render.add_argument("--method", choices=("pixel", "map"), default="pixel",
                        help="'pixel': one ray per pixel; 'map': interpolate the 32 x 60 sky map")
    render.add_argument("--no-sun-disk", action="store_true", help="do not draw the sun's disk")
    render.add_argument("--exposure", type=_range_type("--exposure", 0.0, 1.0e12, low_open=True), default=None,
                        help="PNG exposure multiplier on linear sRGB (default: automatic)")
    render.add_argument("--output", "-o", default="sky.exr", help="output EXR path; the PNG is written beside it")
    return parser


def _render(args) -> int:
    import numpy as np

    import skyjax

    if not args.output.lower().endswith(".exr"):
        print(f"skyjax render: error: --output must end in .exr, got {args.output!r}", file=sys.stderr)
        return 2
    wavelengths = args.wavelengths if isinstance(args.wavelengths, tuple) else _wavelengths(args.wavelengths)
    start = time.perf_counter()
    size = f"{args.height} x {args.height}" if args.projection == "fisheye" else f"{args.width} x {args.height}"
    print(f"skyjax render: {args.projection} {size}, {len(wavelengths)} wavelengths, "
          f"sun at {args.sun_elevation:g} deg elevation, {args.sun_azimuth:g} deg azimuth ...", file=sys.stderr, flush=True)
    atmosphere = skyjax.Atmosphere.earth(wavelengths, aerosol_density=args.aerosol_density)
    config = skyjax.SkyConfig(shell_count=args.shells)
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
    mask = np.asarray(image.mask)
    # Auto exposure ignores the sun's disk (pixels brighter than 100 x the median sky).
    sky_only = mask & (np.asarray(skyjax.luminance(spectral, wavelengths)) < 100 * np.median(
        np.asarray(skyjax.luminance(spectral, wavelengths))[mask]))
    skyjax.write_png(png, skyjax.tonemap(rgb, exposure=args.exposure, mask=sky_only))
    elapsed = time.perf_counter() - start
    print(f"wrote {args.output} and {png} ({rgb.shape[1]} x {rgb.shape[0]}, {len(wavelengths)} wavelengths, {elapsed:.1f} s)")
    return 0


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    if args.command == "render":
        return _render(args)
    return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

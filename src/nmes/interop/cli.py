"""``nmes export`` and ``nmes import``.

    nmes export RUN_DIR --format opensim|bids|csv --out DIR [--subject S]
                [--coordinate NAME] [--flexion-negative]
    nmes import FILE --out DIR [--format csv|c3d] [--time COL] [--angle CHANNEL]
                [--angle-unit deg|rad] [--angle-convention vertical|flexion]
                [--amplitude CHANNEL] [--amplitude-scale V_PER_UNIT]
                [--frequency CHANNEL|HZ] [--pulse-width CHANNEL|US]
"""

from __future__ import annotations

from pathlib import Path


def _cmd_export(args) -> int:
    from nmes.errors import ConfigError
    from nmes.interop.export import export

    for flag, value, fmt in (("--subject", args.subject, "bids"),
                             ("--coordinate", args.coordinate, "opensim"),
                             ("--flexion-negative", args.flexion_negative or None, "opensim")):
        if value is not None and args.format != fmt:
            raise ConfigError(flag, f"is only used with --format {fmt}")
    files = export(Path(args.run_dir), args.format, Path(args.out),
                   subject="01" if args.subject is None else args.subject,
                   coordinate="knee_angle_r" if args.coordinate is None else args.coordinate,
                   flexion_sign=-1 if args.flexion_negative else 1)
    print(f"{args.format}: {len(files)} files in {args.out}/")
    for f in files:
        print(f"  {f}")
    return 0


def _number_or_name(text: str):
    try:
        return float(text)
    except ValueError:
        return text


def _cmd_import(args) -> int:
    from nmes.errors import ConfigError
    from nmes.interop.imports import Mapping, from_c3d, from_csv
    from nmes.interop.recording import write_recording
    from nmes.io.outputs import OutputClaim, write_json
    from nmes.io.provenance import provenance

    src = Path(args.file)
    if not src.is_file():
        raise ConfigError("FILE", f"{src} is not a file")
    fmt = args.format or ("c3d" if src.suffix.lower() == ".c3d" else "csv")
    if fmt == "c3d" and args.time is not None:
        raise ConfigError("--time", "is only used with a CSV (a C3D file has its own frame times)")
    m = Mapping(time=(args.time or "time_s") if fmt == "csv" else None, angle=args.angle,
                angle_unit=args.angle_unit, angle_convention=args.angle_convention,
                amplitude=args.amplitude, amplitude_scale=args.amplitude_scale,
                frequency=_number_or_name(args.frequency),
                pulse_width=_number_or_name(args.pulse_width))
    rec = (from_c3d if fmt == "c3d" else from_csv)(src, m)  # checked before claiming
    claim = OutputClaim(Path(args.out))
    with claim:
        write_recording(rec, claim.tmp / "recording.csv")
        write_json(claim.tmp / "recording.json", {
            "source": str(src.resolve()), "format": fmt, "mapping": m.as_dict(),
            "samples": int(rec.time_s.size), "sample_period_s": rec.dt,
            "provenance": provenance(seeds={})})
    print(f"{rec.time_s.size} samples ({rec.time_s[-1]:.3f} s at {1 / rec.dt:g} Hz) in "
          f"{claim.out}/recording.csv")
    return 0


def register(subparsers) -> None:
    from nmes.interop.export import FORMATS

    s = subparsers.add_parser("export", help="write a run folder for OpenSim, BIDS or as CSV",
                              description="Write a run folder (nmes run or nmes hw run) in "
                                          "another tool's format; docs/interop.md.")
    s.add_argument("run_dir", metavar="RUN_DIR")
    s.add_argument("--format", required=True, choices=FORMATS)
    s.add_argument("--out", required=True, help="a new folder for the files")
    s.add_argument("--subject", help="BIDS subject label (default 01)")
    s.add_argument("--coordinate",
                   help="OpenSim coordinate name of the knee (default knee_angle_r)")
    s.add_argument("--flexion-negative", action="store_true",
                   help="OpenSim: flexion counts negative (models such as gait2392)")
    s.set_defaults(func=_cmd_export)

    s = subparsers.add_parser("import", help="a lab recording (CSV, C3D) as a recording "
                                             "for nmes fit",
                              description="Convert a lab recording into DIR/recording.csv "
                                          "(time_s, angle_deg, amplitude_v, frequency_hz, "
                                          "pulse_width_us); docs/interop.md.")
    s.add_argument("file", metavar="FILE")
    s.add_argument("--out", required=True, help="a new folder for recording.csv")
    s.add_argument("--format", choices=("csv", "c3d"), help="default: from the file's suffix")
    s.add_argument("--time", help="CSV time column, s (default time_s)")
    s.add_argument("--angle", default="angle_deg",
                   help="angle column (CSV), or C3D point[:x|y|z] or analog label")
    s.add_argument("--angle-unit", default="deg", choices=("deg", "rad"))
    s.add_argument("--angle-convention", default="vertical", choices=("vertical", "flexion"),
                   help="vertical: shank from the vertical, extension + (nmes); flexion: "
                        "knee flexion, 0 at full extension, thigh horizontal")
    s.add_argument("--amplitude", default="amplitude_v", help="stimulation amplitude channel")
    s.add_argument("--amplitude-scale", type=float, default=1.0,
                   help="volts per unit of the amplitude channel (default 1)")
    s.add_argument("--frequency", default="frequency_hz",
                   help="pulse frequency channel, or a constant in Hz")
    s.add_argument("--pulse-width", default="pulse_width_us",
                   help="pulse width channel, or a constant in us")
    s.set_defaults(func=_cmd_import)

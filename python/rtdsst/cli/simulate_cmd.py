"""``rtdsst simulate``: integrated numerical simulation (Newmark) of the ES / ESS systems."""

from __future__ import annotations

import json

#: Default step of the unreduced system [s]: Newmark period error < 0.1 % below 7 Hz, 0.2 % at 10 Hz.
FULL_SYSTEM_DT = 0.005

SYSTEM_HELP = ("ess: reduced soil + ES [5]; es: ES on a rigid base; full: unreduced soil + ES; "
               "ess-eq: reduced soil, ES driven by the equivalent translation [9]")


def register(subparsers) -> None:
    from rtdsst.sim.integrated import SYSTEMS

    p = subparsers.add_parser(
        "simulate",
        help="integrated numerical simulation of the ES / ESS system",
        description="Integrated numerical simulation (Newmark average acceleration, the test's ground motion "
        "resampled onto the integration step as the loop's is: motion.interpolation). " + SYSTEM_HELP,
    )
    p.add_argument("config", nargs="?", help="test description (TOML); default: the paper's system")
    from rtdsst.motion import add_motion_arguments

    # --motion, --pga / --level and the reader options override the config's [motion];
    # no resampling option: the motion is interpolated linearly onto the integration step.
    add_motion_arguments(p, resampling=False, overrides=True)
    p.add_argument("--system", choices=SYSTEMS, default="ess", help=SYSTEM_HELP)
    p.add_argument("--dt", type=float, metavar="S",
                   help="integration step [s] (default 1 / loop.rate; 5 ms for --system full, whose every "
                   "step is a sparse solve of the whole soil)")
    p.add_argument("--duration", type=float, metavar="S", help="simulate only the first S seconds")
    p.add_argument("--nonlinear", action="store_true", help="hysteretic ES springs ([structure.nonlinear])")
    p.add_argument("--out", metavar="FILE", help="write the time histories (.npz or .csv)")
    p.add_argument("--json", action="store_true", help="print the peaks as JSON")
    p.add_argument("--cache-dir", metavar="DIR", help="model cache folder")
    p.set_defaults(func=run)


def run(args) -> int:
    import numpy as np

    from rtdsst.cli.overrides import apply_overrides
    from rtdsst.config import load_config
    from rtdsst.errors import ConfigError
    from rtdsst.loop.build import loop_motion
    from rtdsst.models.coupling import SoilBlock
    from rtdsst.models.es import ESModel
    from rtdsst.progress import StderrProgress
    from rtdsst.sim.integrated import simulate

    config = apply_overrides(load_config(args.config), args)
    if args.dt is not None and not (args.dt > 0 and args.dt <= 0.05):
        raise ConfigError(f"--dt {args.dt}: expected a time step in (0, 0.05] s")
    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"--duration {args.duration}: expected a positive number of seconds")
    if args.out and not args.out.lower().endswith((".npz", ".csv")):
        raise ConfigError(f"--out {args.out}: expected a file name ending in .npz or .csv")
    if args.dt is not None:
        dt = args.dt
    else:
        dt = FULL_SYSTEM_DT if args.system == "full" else 1.0 / config.loop.rate
    motion = loop_motion(config, dt)  # the test's motion (within the drive's band) on the integration grid
    acc_dt, name = float(motion.dt), motion.name
    acc = np.asarray(motion.acceleration, dtype=float)
    nonlinear = bool(args.nonlinear)
    progress = StderrProgress()
    soil = None
    if args.system == "es":
        es = ESModel.from_spec(config.structure)
    elif args.system == "full":
        from rtdsst.models.pipeline import cached_soil_model

        es = ESModel.from_spec(config.structure)
        soil = SoilBlock.full(cached_soil_model(config, cache_dir=args.cache_dir, progress=progress))
    else:
        from rtdsst.models.pipeline import build_reduced_model

        model = build_reduced_model(config, cache_dir=args.cache_dir, progress=progress)
        es, soil = model.es, model.soil_block
    if nonlinear and not es.has_springs:
        raise ConfigError("--nonlinear: structure.source = 'files': a specimen from matrix files has no storey "
                          "springs to yield")
    if nonlinear and not es.is_nonlinear:
        raise ConfigError("--nonlinear: [structure.nonlinear] model is 'linear'; set it to 'bilinear' or 'bouc-wen'")
    progress("simulating", 0.0)
    result = simulate(args.system, es, acc, acc_dt, soil=soil, dt=dt, nonlinear=nonlinear)
    progress("simulating", 1.0)
    if args.out:
        result.save(args.out)
    peaks = result.peaks()
    peaks.update(motion=name, pga=float(abs(acc).max()), dt=dt, duration=float(result.time[-1]))
    if args.json:
        print(json.dumps(peaks, indent=2))
        return 0
    print(f"system {args.system}, motion {name} (PGA {peaks['pga']:.3f} m/s^2), dt {dt * 1e3:g} ms, "
          f"{peaks['duration']:.2f} s")
    print(f"{'DOF':<12}{'abs acc [m/s^2]':>18}{'rel disp [mm]':>16}{'drift [mm]':>13}")
    for j, label in enumerate(peaks["labels"]):
        print(f"{label:<12}{peaks['absolute_acceleration'][j]:>18.4f}"
              f"{1e3 * peaks['relative_displacement'][j]:>16.3f}{1e3 * peaks['drift'][j]:>13.3f}")
    print(f"base shear [kN]: {peaks['base_shear'] / 1e3:.3f}")
    print(f"foundation: uh_ddot {peaks['foundation_acc_h']:.4f} m/s^2, uphi_ddot {peaks['foundation_acc_phi']:.4f} "
          f"rad/s^2, centre absolute {peaks['foundation_abs_acc']:.4f} m/s^2")
    if args.out:
        print(f"time histories written to {args.out}")
    return 0

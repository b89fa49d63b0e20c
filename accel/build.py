"""``python3 -m accel build | status | clean``: make, show or remove the compiled build.

Information
-----------
``build`` compiles ``accel.COMPILED`` and the plant's generated modules for
the default airframe (``plant.params.HEXA_XL``: the derivative, the derivative
with inflow and the unrolled RK4 step, whose text ``plant.dynamics`` writes)
with mypyc into ``build/accel/`` and writes ``manifest.json`` with the SHA-256
of every source. It compiles into a new directory and swaps it in at the end,
so a failed or interrupted build leaves the previous one as it was. The C
compiler's output goes to ``build/accel.log``. An up-to-date build is left
alone unless ``--force``.

mypyc needs the sources to type-check (``mypy`` runs first, with
``--ignore-missing-imports --follow-imports=silent``); a type error stops the
build with the checker's message, and everything keeps running interpreted.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import accel

LOG = accel.BUILD_DIR.parent / "accel.log"


def _generated_sources() -> dict[str, str]:
    """Module name -> text of the plant's generated modules for the default airframe."""
    os.environ[accel.ENV_INTERPRETED] = "1"  # generate with the reference sources
    from plant import dynamics
    from plant.params import HEXA_XL

    texts = [
        dynamics.derivative_module_source(HEXA_XL),
        dynamics.derivative_module_source(HEXA_XL, with_inflow=True),
        dynamics.rk4_module_source(),
    ]
    return {dynamics.specialised_module_name(t): t for t in texts}


def _source_hashes() -> dict[str, str]:
    return {m: accel.sha256_file(accel.source_path(m)) for m in accel.COMPILED}


_LOW_OPT_SOURCES: frozenset[str] = frozenset({"__native_firmware___law___step.c"})
"""C files compiled at ``_LOW_OPT_FLAG`` instead of mypyc's -O3: the law's one long
function (``law_step``, 3 MB of C) takes gcc about 20 minutes at -O2 or -O3 on the 2-core
machines here and one at -O1, while the law is under 5 % of a flight's time."""
_LOW_OPT_FLAG = "-O1"


def _parallel_build_ext() -> type:
    """setuptools' ``build_ext`` with the C files of one extension compiled in parallel.

    mypyc makes one extension (the group's shared library) of some forty C files, and
    ``build_ext --parallel`` only spreads *extensions* over processes, so gcc would run
    one file at a time. This runs one gcc per CPU, the largest files first (the law's
    file alone is a quarter of the work). The commands are exactly the ones the serial
    compile would run (the compiler's own ``_setup_compile``, ``_get_cc_args`` and
    ``_compile``), so the objects are the same.
    """
    from concurrent.futures import ThreadPoolExecutor

    from setuptools.command.build_ext import build_ext

    jobs = os.cpu_count() or 1

    class ParallelBuildExt(build_ext):  # type: ignore[misc]
        def build_extension(self, ext: object) -> None:
            cc = self.compiler

            def compile_all(
                sources: list[str],
                output_dir: str | None = None,
                macros: list[object] | None = None,
                include_dirs: list[str] | None = None,
                debug: bool = False,
                extra_preargs: list[str] | None = None,
                extra_postargs: list[str] | None = None,
                depends: list[str] | None = None,
            ) -> list[str]:
                macros, objects, extra_postargs, pp_opts, build = cc._setup_compile(
                    output_dir, macros, include_dirs, sources, depends, extra_postargs
                )
                cc_args = cc._get_cc_args(pp_opts, debug, extra_preargs)

                def one(obj: str) -> None:
                    src, src_ext = build[obj]
                    post = list(extra_postargs or [])
                    if os.path.basename(src) in _LOW_OPT_SOURCES:
                        post.append(_LOW_OPT_FLAG)  # the last -O wins
                    cc._compile(obj, src, src_ext, cc_args, post, pp_opts)

                todo = sorted(build, key=lambda o: -os.path.getsize(build[o][0]))
                with ThreadPoolExecutor(jobs) as pool:
                    for _ in pool.map(one, todo):  # re-raises the first failure
                        pass
                return list(objects)

            cc.compile = compile_all
            super().build_extension(ext)

    return ParallelBuildExt


def _compile_stage(stage_dir: Path, gen_dir: Path) -> None:
    """Run mypyc and the C compiler (in a child process, output to the log)."""
    from mypyc.build import mypycify
    from setuptools import setup

    os.chdir(accel.ROOT)
    paths = [str(accel.source_path(m).relative_to(accel.ROOT)) for m in accel.COMPILED]
    paths += sorted(str(p) for p in gen_dir.glob("*.py"))
    ext_modules = mypycify(
        [
            "--ignore-missing-imports",
            "--follow-imports=silent",
            "--cache-dir",
            str(stage_dir / "mypy_cache"),
            *paths,
        ],
        opt_level="3",
        # one C file per module: the C compiler works on them in parallel, and
        # one file of the whole group takes gcc far longer than its parts
        multi_file=True,
        target_dir=str(stage_dir / "c"),
        group_name=accel.GROUP_NAME,
    )
    setup(
        name="hexamac-accel",
        ext_modules=ext_modules,
        cmdclass={"build_ext": _parallel_build_ext()},
        script_args=[
            "build_ext",
            "--build-lib",
            str(stage_dir / "lib"),
            "--build-temp",
            str(stage_dir / "tmp"),
        ],
    )


def _extension(lib: Path, module: str) -> Path:
    return lib.joinpath(*module.split(".")).with_name(module.split(".")[-1] + accel.ext_suffix())


def build(force: bool = False, quiet: bool = False) -> int:
    """Build (or keep an up-to-date build); returns a process exit code."""

    def say(msg: str) -> None:
        if not quiet:
            print(f"accel: {msg}", flush=True)

    table, reason = accel.check_build(accel.read_manifest())
    if table and not force:
        say(f"up to date ({reason})")
        return 0
    try:
        import mypyc  # noqa: F401
    except ImportError:
        print("accel: mypyc is not installed (pip install -e '.[accel]'); running interpreted")
        return 1
    accel.BUILD_DIR.parent.mkdir(parents=True, exist_ok=True)
    stage = accel.BUILD_DIR.parent / "accel.new"
    shutil.rmtree(stage, ignore_errors=True)
    gen_dir = stage / "gen"
    gen_dir.mkdir(parents=True)
    generated = _generated_sources()
    for name, text in generated.items():
        (gen_dir / f"{name}.py").write_text(text)
    before = _source_hashes()
    n = len(accel.COMPILED) + len(generated)
    say(f"compiling {n} modules with mypyc (a few minutes; compiler output in {LOG})")
    t0 = time.monotonic()
    with LOG.open("w") as log:
        proc = subprocess.run(
            [sys.executable, "-m", "accel.build", "_compile", str(stage), str(gen_dir)],
            stdout=log,
            stderr=subprocess.STDOUT,
            cwd=accel.ROOT,
            env={**os.environ, accel.ENV_INTERPRETED: "1"},
            check=False,
        )
    if proc.returncode != 0:
        lines = [ln for ln in LOG.read_text().splitlines() if "error" in ln.lower()]
        print("accel: the build failed; running interpreted. First errors:", file=sys.stderr)
        for ln in lines[:15]:
            print("  " + ln, file=sys.stderr)
        shutil.rmtree(stage, ignore_errors=True)
        return 1
    if _source_hashes() != before:
        print("accel: sources changed during the build; run it again", file=sys.stderr)
        shutil.rmtree(stage, ignore_errors=True)
        return 1
    lib = stage / "lib"
    modules: dict[str, dict[str, str | None]] = {}
    for m in accel.COMPILED:
        so = _extension(lib, m)
        modules[m] = {
            "extension": str(so.relative_to(stage)),
            "source": str(accel.source_path(m).relative_to(accel.ROOT)),
            "sha256": before[m],
        }
    for name in generated:
        so = _extension(lib, name)
        modules[name] = {"extension": str(so.relative_to(stage)), "source": None, "sha256": None}
    group = f"{accel.GROUP_NAME}__mypyc"
    modules[group] = {
        "extension": str(_extension(lib, group).relative_to(stage)),
        "source": None,
        "sha256": None,
    }
    missing = [k for k, v in modules.items() if not (stage / str(v["extension"])).is_file()]
    if missing:
        print(f"accel: the build made no extension for {missing[0]}", file=sys.stderr)
        return 1
    for sub in ("c", "tmp", "mypy_cache"):
        shutil.rmtree(stage / sub, ignore_errors=True)
    manifest = {
        "format": accel.MANIFEST_FORMAT,
        "ext_suffix": accel.ext_suffix(),
        "python": sys.version.split()[0],
        "mypy": _mypy_version(),
        "built_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "modules": modules,
    }
    (stage / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    old = accel.BUILD_DIR.parent / "accel.old"
    shutil.rmtree(old, ignore_errors=True)
    if accel.BUILD_DIR.exists():
        accel.BUILD_DIR.rename(old)
    stage.rename(accel.BUILD_DIR)
    shutil.rmtree(old, ignore_errors=True)
    say(f"built {len(modules)} extensions in {time.monotonic() - t0:.0f} s into {accel.BUILD_DIR}")
    return 0


def _mypy_version() -> str:
    from mypy.version import __version__

    return str(__version__)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python3 -m accel",
        description="Make, show or remove the mypyc build of the hot modules (docs/accel.md).",
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build", help="compile (skipped when the build is up to date)")
    b.add_argument("--force", action="store_true", help="rebuild even if up to date")
    b.add_argument("--quiet", action="store_true", help="print only errors")
    sub.add_parser("status", help="say whether the compiled build would be used, and why")
    sub.add_parser("clean", help="remove build/accel")
    c = sub.add_parser("_compile", help=argparse.SUPPRESS)
    c.add_argument("stage")
    c.add_argument("gen")
    args = ap.parse_args(argv)
    if args.cmd == "build":
        return build(force=args.force, quiet=args.quiet)
    if args.cmd == "status":
        print(accel.status())
        return 0
    if args.cmd == "clean":
        shutil.rmtree(accel.BUILD_DIR, ignore_errors=True)
        print(f"accel: removed {accel.BUILD_DIR}")
        return 0
    _compile_stage(Path(args.stage), Path(args.gen))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Run a command inside a real Linux kernel with vcan0/vcan1, under QEMU software emulation.

This machine's own kernel has no CAN support; a stock Debian kernel has ``vcan``. The harness
boots that kernel in QEMU (TCG: no KVM needed) with the host's whole root filesystem shared
read-only over 9p, so the repository, the host Python and its packages are all visible at
their host paths. Inside, it loads ``can_raw``, ``can_bcm`` and ``vcan``, creates and brings up
the vcan interfaces (``ip link add dev vcan0 type vcan; ip link set up dev vcan0``), runs the
command as root in the host's working directory and powers off. Writable inside the guest:
/tmp, /var/tmp and HOME (overlays of the host folders: changes stay in the guest's RAM and are
discarded), /run and /dev/shm (empty), and the output folder (shared read-write at its host
path: what the command writes there is on the host afterwards). All else is read-only.

Prepare once (installs Debian packages and unpacks the kernel into the cache; ``.ci/run``)::

    python3 -m tests.vcan.guest prepare        # idempotent; ~1 s when already prepared
    python3 -m tests.vcan.guest status         # exit 0 if a guest can run here, else why not
    python3 -m tests.vcan.guest run --out /tmp/o -- candump -l -T 500 vcan0

Python API (``tests/test_vcan_guest.py`` imports it as ``vcan.guest``)::

    reasons = guest.unavailable()              # [] if the guest can run here
    res = guest.run(["python3", "-m", "x"], out_dir=tmp_path, timeout=300)
    res.returncode, res.stdout, res.stderr, res.boot_s, res.wall_s

The cache is ``$SOFTARM_VCAN_CACHE`` or ``~/.cache/softarm-vcan``: one folder per kernel
version holding the unpacked package (``dpkg -x``, depmod'ed; nothing goes into /boot), and an
initramfs that loads the virtio, 9p and overlay modules and hands over to guest_boot.sh.
Only ``prepare`` installs or downloads anything; ``run`` never does.
"""

from __future__ import annotations

import argparse
import fcntl
import json
import lzma
import os
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

CACHE_ENV: str = "SOFTARM_VCAN_CACHE"
DEFAULT_CACHE: Path = Path.home() / ".cache" / "softarm-vcan"
#: Debian packages the harness needs on the host (busybox-static goes into the initramfs).
PACKAGES: tuple[str, ...] = ("qemu-system-x86", "can-utils", "kmod", "iproute2",
                             "busybox-static")
KERNEL_META_PACKAGE: str = "linux-image-amd64"
#: Wait for a dpkg lock held by another apt run instead of failing at once.
APT_LOCK_WAIT: tuple[str, ...] = ("-o", "DPkg::Lock::Timeout=300")
#: Modules the initramfs loads (with their dependencies) to mount the host root.
INITRD_MODULES: tuple[str, ...] = ("virtio_pci", "9pnet_virtio", "9p", "overlay")
#: Bump when the initramfs layout changes: prepare then rebuilds it (not the kernel tree).
INITRD_FORMAT: int = 1
DEFAULT_INTERFACES: tuple[str, ...] = ("vcan0", "vcan1")
QEMU: str = "qemu-system-x86_64"
STAGE2: Path = Path(__file__).resolve().with_name("guest_boot.sh")
EXIT_TIMEOUT: int = 124  #: CLI exit code when the guest hit its timeout (as timeout(1))
EXIT_HARNESS: int = 125  #: CLI exit code when the guest could not be prepared or booted
#: Characters that cannot appear in a path passed on the kernel command line or to -fsdev.
_BAD_PATH_CHARS: str = " \t\n\"',="

_INIT = """#!/bin/busybox sh
/bin/busybox --install -s /bin
export PATH=/bin
mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev
while read -r m; do
    insmod "/modules/$m" || echo "softarm-init: insmod $m failed"
done < /modules/order
mount -t 9p -o trans=virtio,version=9p2000.L,ro,cache=loose,msize=512000 rootfs /newroot \\
    || { echo "softarm-init: cannot mount the host root"; poweroff -f; }
exec sh "/newroot$softarm_stage2"
"""


class GuestError(RuntimeError):
    """The guest could not be prepared, booted or finished (``result``: what was collected)."""

    def __init__(self, message: str, result: GuestResult | None = None,
                 timed_out: bool = False) -> None:
        super().__init__(message)
        self.result = result
        self.timed_out = timed_out


@dataclass(frozen=True)
class GuestKernel:
    """A prepared kernel: ``root`` is the unpacked package (``root/boot/vmlinuz-<version>``,
    ``root/lib/modules/<version>``), ``initrd`` the harness's initramfs."""

    version: str
    root: Path
    vmlinuz: Path
    initrd: Path


@dataclass(frozen=True)
class GuestResult:
    """One guest run: the command's exit code, its stdout/stderr, the serial console (kernel
    and init messages), the output folder, seconds from power-on to the command's start as the
    guest counts them (``boot_s``) and host wall-clock seconds of the whole run (``wall_s``)."""

    returncode: int
    stdout: str
    stderr: str
    console: str
    out_dir: Path | None
    boot_s: float
    wall_s: float


def cache_dir(cache: Path | str | None = None) -> Path:
    """The cache folder: ``cache``, else ``$SOFTARM_VCAN_CACHE``, else ~/.cache/softarm-vcan."""
    if cache is not None:
        return Path(cache)
    return Path(os.environ.get(CACHE_ENV) or DEFAULT_CACHE)


def find_kernel(cache: Path | str | None = None) -> GuestKernel | None:
    """The newest prepared kernel in the cache, or None."""
    root = cache_dir(cache)
    if not root.is_dir():
        return None
    found: list[GuestKernel] = []
    for meta in root.glob("*/kernel.json"):
        try:
            info = json.loads(meta.read_text())
        except (OSError, ValueError):
            continue
        if info.get("initrd_format") != INITRD_FORMAT:
            continue
        d = meta.parent
        k = GuestKernel(info["version"], d / "root", d / "root" / "boot" /
                        f"vmlinuz-{info['version']}", d / "initrd.cpio")
        if k.vmlinuz.is_file() and k.initrd.is_file():
            found.append(k)
    return max(found, key=lambda k: k.version) if found else None


def missing_packages() -> list[str]:
    """Those of PACKAGES that dpkg does not list as installed."""
    if shutil.which("dpkg-query") is None:
        return list(PACKAGES)
    out = subprocess.run(["dpkg-query", "-W", "-f=${Package} ${db:Status-Status}\\n",
                          *PACKAGES], capture_output=True, text=True, check=False).stdout
    installed = {ln.split()[0] for ln in out.splitlines() if ln.endswith(" installed")}
    return [p for p in PACKAGES if p not in installed]


def unavailable(cache: Path | str | None = None) -> list[str]:
    """Why a guest cannot run on this machine (empty list: it can)."""
    reasons: list[str] = []
    if not sys.platform.startswith("linux"):
        reasons.append(f"not Linux ({sys.platform})")
    elif os.geteuid() != 0:
        reasons.append("not root (the guest shares the whole root filesystem over 9p)")
    if shutil.which(QEMU) is None:
        reasons.append(f"no {QEMU} (Debian package qemu-system-x86)")
    for tool, pkg in (("modprobe", "kmod"), ("ip", "iproute2")):
        if shutil.which(tool, path="/usr/sbin:/sbin:/usr/bin:/bin") is None:
            reasons.append(f"no {tool} (Debian package {pkg})")
    if find_kernel(cache) is None:
        reasons.append(f"no prepared guest kernel in {cache_dir(cache)}")
    if reasons:
        reasons.append("run `python3 -m tests.vcan.guest prepare` (as root) to set it up")
    return reasons


# --- prepare ------------------------------------------------------------------------------


def _sh(argv: Sequence[str], cwd: Path | None = None) -> str:
    """Run a host command; its stdout, or GuestError naming the command and its stderr."""
    proc = subprocess.run(list(argv), cwd=cwd, capture_output=True, text=True, check=False,
                          env={**os.environ, "DEBIAN_FRONTEND": "noninteractive"})
    if proc.returncode != 0:
        raise GuestError(f"`{shlex.join(argv)}` failed ({proc.returncode}): "
                         f"{proc.stderr.strip()[-2000:]}")
    return proc.stdout


@contextmanager
def _locked(cache: Path) -> Iterator[None]:
    cache.mkdir(parents=True, exist_ok=True)
    with (cache / ".lock").open("w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _kernel_package() -> str:
    """The linux-image-<version>-amd64 package that linux-image-amd64 depends on."""
    out = _sh(["apt-cache", "depends", KERNEL_META_PACKAGE])
    for line in out.splitlines():
        dep = line.strip().removeprefix("Depends:").strip()
        if line.strip().startswith("Depends:") and dep.startswith("linux-image-"):
            return dep
    raise GuestError(f"{KERNEL_META_PACKAGE} has no linux-image-* dependency:\n{out}")


def _module_order(moddir: Path, wanted: Sequence[str]) -> list[Path]:
    """Module files (relative to ``moddir``) for ``wanted`` and their dependencies, each after
    what it depends on, from modules.dep; built-in modules are skipped."""
    deps: dict[str, list[str]] = {}
    for line in (moddir / "modules.dep").read_text().splitlines():
        mod, _, rest = line.partition(":")
        deps[mod] = rest.split()
    by_name = {Path(m).name.split(".ko")[0].replace("-", "_"): m for m in deps}
    builtin = {Path(m).name.split(".ko")[0].replace("-", "_")
               for m in (moddir / "modules.builtin").read_text().split()}
    order: list[str] = []

    def visit(mod: str) -> None:
        if mod not in order:
            for dep in deps[mod]:
                visit(dep)
            order.append(mod)

    for name in wanted:
        if name in builtin:
            continue
        if name not in by_name:
            raise GuestError(f"kernel module {name} not found in {moddir}")
        visit(by_name[name])
    return [Path(m) for m in order]


def _cpio_entry(name: str, mode: int, data: bytes = b"", rdev: tuple[int, int] = (0, 0),
                ino: int = 0) -> bytes:
    """One entry of a newc cpio archive (the initramfs format), 4-byte aligned."""
    fields = (ino, mode, 0, 0, 1, 0, len(data), 0, 0, rdev[0], rdev[1], len(name) + 1, 0)
    head = b"070701" + b"".join(b"%08X" % f for f in fields) + name.encode() + b"\0"
    head += b"\0" * (-len(head) % 4)
    return head + data + b"\0" * (-len(data) % 4)


def build_initrd(kernel_root: Path, version: str, out: Path) -> None:
    """Write the initramfs: static busybox, the INITRD_MODULES chain and the /init script."""
    busybox = Path("/usr/bin/busybox")
    if not busybox.is_file():
        raise GuestError("no /usr/bin/busybox (Debian package busybox-static)")
    moddir = kernel_root / "lib" / "modules" / version
    entries: list[tuple[str, int, bytes, tuple[int, int]]] = [
        (d, 0o40755, b"", (0, 0)) for d in ("bin", "dev", "proc", "sys", "newroot", "modules")]
    entries.append(("dev/console", 0o20600, b"", (5, 1)))
    entries.append(("bin/busybox", 0o100755, busybox.read_bytes(), (0, 0)))
    order: list[str] = []
    for k, rel in enumerate(_module_order(moddir, INITRD_MODULES)):
        data = (moddir / rel).read_bytes()
        if rel.name.endswith(".xz"):
            data = lzma.decompress(data)
        elif not rel.name.endswith(".ko"):
            raise GuestError(f"unsupported module compression: {rel}")
        order.append(f"{k:02d}-{rel.name.split('.ko')[0]}.ko")
        entries.append((f"modules/{order[-1]}", 0o100644, data, (0, 0)))
    entries.append(("modules/order", 0o100644, ("\n".join(order) + "\n").encode(), (0, 0)))
    entries.append(("init", 0o100755, _INIT.encode(), (0, 0)))
    with out.open("wb") as fh:
        for ino, (name, mode, data, rdev) in enumerate(entries, start=1):
            fh.write(_cpio_entry(name, mode, data, rdev, ino))
        fh.write(_cpio_entry("TRAILER!!!", 0))


def _unpack_kernel(cache: Path, log: TextLog) -> GuestKernel:
    """Download linux-image-<version>-amd64, unpack it into the cache, depmod, build initrd."""
    pkg = _kernel_package()
    work = Path(tempfile.mkdtemp(prefix=".unpack-", dir=cache))
    work.chmod(0o755)
    try:
        log(f"downloading {pkg}")
        _sh(["apt-get", "download", "-o", "APT::Sandbox::User=root", pkg], cwd=work)
        (deb,) = work.glob("*.deb")
        _sh(["dpkg", "-x", str(deb), str(work / "root")])
        deb.unlink()
        (vmlinuz,) = (work / "root" / "boot").glob("vmlinuz-*")
        version = vmlinuz.name.removeprefix("vmlinuz-")
        _sh(["depmod", "-b", str(work / "root"), version])
        final = cache / version
        if final.exists():
            shutil.rmtree(final)
        work.rename(final)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    return _finish(final, version, log)


def _finish(folder: Path, version: str, log: TextLog) -> GuestKernel:
    """Build the initramfs of an unpacked kernel and mark it ready (kernel.json)."""
    log(f"building the initramfs of {version}")
    build_initrd(folder / "root", version, folder / "initrd.cpio")
    (folder / "kernel.json").write_text(json.dumps(
        {"version": version, "initrd_format": INITRD_FORMAT}) + "\n")
    kernel = find_kernel(folder.parent)
    assert kernel is not None and kernel.version == version
    return kernel


class TextLog:
    """Progress lines of prepare, on stderr (``quiet``: none)."""

    def __init__(self, quiet: bool = False) -> None:
        self.quiet = quiet

    def __call__(self, msg: str) -> None:
        if not self.quiet:
            print(f"vcan guest: {msg}", file=sys.stderr, flush=True)


def prepare(cache: Path | str | None = None, install: bool = True,
            log: TextLog | None = None) -> GuestKernel:
    """Make the guest runnable: install missing PACKAGES (apt-get update once first), download
    and unpack the kernel into the cache. Idempotent; a no-op when everything is there.
    ``install=False``: only check, GuestError naming what is missing."""
    log = log or TextLog()
    root = cache_dir(cache)
    with _locked(root):
        pkgs = missing_packages()
        kernel = find_kernel(root)
        if kernel is not None and not pkgs:
            return kernel
        if not install:
            raise GuestError(f"missing: packages {pkgs or 'none'}, kernel "
                             f"{'ok' if kernel else 'not prepared'} (run prepare to install)")
        log("apt-get update")
        _sh(["apt-get", *APT_LOCK_WAIT, "update", "-q"])
        if pkgs:
            log(f"apt-get install {' '.join(pkgs)}")
            _sh(["apt-get", *APT_LOCK_WAIT, "install", "-y", "-q", "--no-install-recommends",
                 *pkgs])
        if kernel is not None:
            return kernel
        for meta in root.glob("*/root/boot/vmlinuz-*"):  # unpacked, older initramfs format
            version = meta.name.removeprefix("vmlinuz-")
            if (root / version / "root").is_dir():
                return _finish(root / version, version, log)
        return _unpack_kernel(root, log)


# --- run ----------------------------------------------------------------------------------


def _check_path(what: str, path: Path) -> str:
    text = str(path)
    if not path.is_absolute() or any(c in text for c in _BAD_PATH_CHARS):
        raise ValueError(f"{what}: {text!r} must be absolute and free of {_BAD_PATH_CHARS!r}")
    return text


def guest_env(kernel: GuestKernel, env: Mapping[str, str] | None = None) -> dict[str, str]:
    """The command's environment in the guest: PATH (this Python's folder first, sbin folders
    included), HOME, LANG, the host's PYTHONPATH/VIRTUAL_ENV/PYENV_* if set,
    SOFTARM_GUEST=1, SOFTARM_GUEST_MODULES (``modprobe -d "$SOFTARM_GUEST_MODULES" NAME`` loads
    any other module of the guest kernel), then ``env`` on top."""
    path = [str(Path(sys.executable).parent), *os.environ.get("PATH", "").split(":")]
    path += [d for d in ("/usr/local/bin", "/usr/sbin", "/usr/bin", "/sbin", "/bin")
             if d not in path]
    out = {"PATH": ":".join(p for p in path if p), "HOME": str(Path.home()),
           "LANG": "C.UTF-8", "TERM": "dumb", "SOFTARM_GUEST": "1",
           "SOFTARM_GUEST_MODULES": str(kernel.root)}
    for key in ("PYTHONPATH", "VIRTUAL_ENV", "PYENV_ROOT", "PYENV_VERSION", "LC_ALL"):
        if key in os.environ:
            out[key] = os.environ[key]
    out.update(env or {})
    return out


def _qemu_argv(kernel: GuestKernel, job: Path, out_dir: Path | None, cpus: int,
               memory_mb: int, interfaces: Sequence[str]) -> list[str]:
    params = {"softarm_stage2": _check_path("stage2", STAGE2),
              "softarm_job": _check_path("job", job),
              "softarm_out": _check_path("out_dir", out_dir) if out_dir else "",
              "softarm_kdir": _check_path("kernel root", kernel.root),
              "softarm_home": _check_path("HOME", Path.home()),
              "softarm_vcan": ",".join(interfaces)}
    append = ("console=ttyS0 quiet loglevel=3 panic=-1 mitigations=off tsc=reliable "
              "no_timer_check " + " ".join(f"{k}={v}" for k, v in params.items()))
    argv = [QEMU, "-machine", "q35", "-accel", "tcg,thread=multi", "-cpu", "max",
            "-smp", str(cpus), "-m", f"{memory_mb}M", "-nodefaults", "-no-user-config",
            "-display", "none", "-no-reboot", "-serial", f"file:{job}/console.log",
            "-kernel", str(kernel.vmlinuz), "-initrd", str(kernel.initrd), "-append", append,
            "-fsdev", "local,id=fsroot,path=/,security_model=none,readonly=on,multidevs=remap",
            "-device", "virtio-9p-pci,fsdev=fsroot,mount_tag=rootfs",
            "-fsdev", f"local,id=fsjob,path={job},security_model=none",
            "-device", "virtio-9p-pci,fsdev=fsjob,mount_tag=softarm_job"]
    if out_dir is not None:
        argv += ["-fsdev", f"local,id=fsout,path={out_dir},security_model=none",
                 "-device", "virtio-9p-pci,fsdev=fsout,mount_tag=softarm_out"]
    return argv


def _read(path: Path) -> str:
    return path.read_text(errors="replace") if path.is_file() else ""


def _stop(proc: subprocess.Popen[bytes]) -> None:
    """End QEMU (its own process group, started by us): SIGTERM, then SIGKILL after 5 s."""
    if proc.poll() is not None:
        return
    for sig, wait_s in ((signal.SIGTERM, 5.0), (signal.SIGKILL, 10.0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        try:
            proc.wait(timeout=wait_s)
            return
        except subprocess.TimeoutExpired:
            continue


def run(argv: Sequence[str], *, out_dir: Path | str | None = None,
        cwd: Path | str | None = None, env: Mapping[str, str] | None = None,
        timeout: float = 600.0, cpus: int = 2, memory_mb: int = 2048,
        interfaces: Sequence[str] = DEFAULT_INTERFACES,
        kernel: GuestKernel | None = None) -> GuestResult:
    """Boot the guest, bring up ``interfaces``, run ``argv`` in ``cwd`` (default: this
    process's working directory) with guest_env(env) and return its result.

    ``out_dir`` (created if missing) is shared read-write at the same path. ``timeout``
    [s] bounds the whole run (boot included): QEMU is then killed and GuestError raised, as
    when the guest fails to boot or to set up the interfaces; ``err.result`` holds the partial
    output. Never installs anything (see prepare); every process started here has ended when
    this returns.
    """
    if not argv:
        raise ValueError("argv: empty command")
    if cpus < 1 or memory_mb < 256:
        raise ValueError(f"cpus={cpus} must be >= 1 and memory_mb={memory_mb} >= 256")
    for name in interfaces:
        if not name or len(name) > 15 or any(c in name for c in " ,/\t\n"):
            raise ValueError(f"interfaces: bad interface name {name!r}")
    out_path = Path(out_dir).resolve() if out_dir is not None else None
    if out_path is not None:
        _check_path("out_dir", out_path)
    kernel = kernel or find_kernel()
    if kernel is None:
        raise GuestError("; ".join(unavailable()))
    workdir = Path(cwd or os.getcwd()).resolve()
    if out_path is not None:
        out_path.mkdir(parents=True, exist_ok=True)
    job = Path(tempfile.mkdtemp(prefix="softarm-vcan-job-"))
    try:
        exports = " ".join(shlex.quote(f"{k}={v}") for k, v in guest_env(kernel, env).items())
        (job / "job.sh").write_text(f"cd {shlex.quote(str(workdir))} || exit 125\n"
                                    f"exec env -i {exports} {shlex.join(argv)}\n")
        t0 = time.monotonic()
        qemu = _qemu_argv(kernel, job, out_path, cpus, memory_mb, interfaces)
        with (job / "qemu.log").open("wb") as qlog:
            proc = subprocess.Popen(qemu, stdin=subprocess.DEVNULL, stdout=qlog,
                                    stderr=subprocess.STDOUT, start_new_session=True)
        timed_out = False
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            timed_out = True
        finally:
            _stop(proc)
        wall = time.monotonic() - t0
        rc_text = _read(job / "rc").strip()
        boot = _read(job / "boot_s").strip()
        result = GuestResult(int(rc_text) if rc_text else -1, _read(job / "stdout"),
                             _read(job / "stderr"),
                             _read(job / "console.log") + _read(job / "qemu.log"),
                             out_path, float(boot) if boot else float("nan"), wall)
        if timed_out:
            raise GuestError(f"guest timed out after {timeout:.0f} s; console tail:\n"
                             f"{result.console[-3000:]}", result, timed_out=True)
        if not rc_text:
            why = _read(job / "setup_error").strip() or "guest ended without an exit code"
            raise GuestError(f"{why} (QEMU exit {proc.returncode}); console tail:\n"
                             f"{result.console[-3000:]}", result)
        return result
    finally:
        shutil.rmtree(job, ignore_errors=True)


# --- CLI ----------------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python3 -m tests.vcan.guest", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cache", type=Path, default=None,
                   help=f"cache folder (default ${CACHE_ENV} or {DEFAULT_CACHE})")
    sub = p.add_subparsers(dest="cmd", required=True)
    pp = sub.add_parser("prepare", help="install what is missing, download the kernel")
    pp.add_argument("--no-install", action="store_true", help="only check (exit 125 if not ready)")
    pp.add_argument("--quiet", action="store_true")
    sub.add_parser("status", help="exit 0 if a guest can run here, else print why not")
    pr = sub.add_parser("run", help="run a command in the guest (after --)")
    pr.add_argument("--out", type=Path, default=None, help="output folder shared read-write")
    pr.add_argument("--timeout", type=float, default=600.0, help="whole run [s] (default 600)")
    pr.add_argument("--cpus", type=int, default=2, help="guest vCPUs (default 2)")
    pr.add_argument("--memory", type=int, default=2048, help="guest memory [MiB] (default 2048)")
    pr.add_argument("--interfaces", default=",".join(DEFAULT_INTERFACES),
                    help="comma-separated vcan interfaces (default vcan0,vcan1)")
    pr.add_argument("command", nargs=argparse.REMAINDER, help="-- CMD [ARGS...]")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point; returns the exit code (run: the guest command's)."""
    args = _parser().parse_args(argv)
    try:
        if args.cmd == "prepare":
            t0 = time.monotonic()
            k = prepare(args.cache, install=not args.no_install, log=TextLog(args.quiet))
            print(f"vcan guest: ready: kernel {k.version} in {k.root.parent} "
                  f"({time.monotonic() - t0:.1f} s)", file=sys.stderr)
            return 0
        if args.cmd == "status":
            reasons = unavailable(args.cache)
            k = find_kernel(args.cache)
            print("\n".join(reasons) if reasons or k is None else
                  f"ready: kernel {k.version} in {k.root.parent}")
            return 1 if reasons else 0
        command = args.command[1:] if args.command[:1] == ["--"] else args.command
        kernel = find_kernel(args.cache)
        if kernel is None:
            raise GuestError("; ".join(unavailable(args.cache)))
        res = run(command, out_dir=args.out, timeout=args.timeout, cpus=args.cpus,
                  memory_mb=args.memory, interfaces=[i for i in args.interfaces.split(",") if i],
                  kernel=kernel)
    except ValueError as exc:
        print(f"vcan guest: {exc}", file=sys.stderr)
        return 2
    except GuestError as exc:
        if exc.result is not None:
            sys.stdout.write(exc.result.stdout)
            sys.stderr.write(exc.result.stderr)
        print(f"vcan guest: {exc}", file=sys.stderr)
        return EXIT_TIMEOUT if exc.timed_out else EXIT_HARNESS
    sys.stdout.write(res.stdout)
    sys.stderr.write(res.stderr)
    print(f"vcan guest: exit {res.returncode}, boot {res.boot_s:.1f} s, "
          f"total {res.wall_s:.1f} s", file=sys.stderr)
    return res.returncode


if __name__ == "__main__":
    sys.exit(main())

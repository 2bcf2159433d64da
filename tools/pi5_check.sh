#!/usr/bin/env bash
# The Pi 5 check under emulation: install the payload wheel with [litert] into an arm64 Debian 12
# (bookworm, Python 3.11, as Raspberry Pi OS Bookworm) root run by qemu-user, then run
# `payload --version`, `payload info` on the bundled model and `payload replay` on the bundled
# sample with --backend litert, numpy and auto, from /tmp. What it proves and what it cannot:
# docs/pi5.md ("Checking an install under emulation").
#
#   sudo tools/pi5_check.sh [WHEEL]
#
# Needs: an x86-64 Debian/Ubuntu host, root (debootstrap, chroot, bind mounts, binfmt_misc) and
# network to the Debian mirror and PyPI. Without WHEEL it builds one from this checkout with
# `$PYTHON -m build --wheel` (PYTHON defaults to .venv/bin/python, else python3).
# Environment:
#   PI5_ROOT    the arm64 root (default /var/tmp/payload-pi5-root; kept and reused on reruns)
#   PI5_MIRROR  Debian mirror (default http://deb.debian.org/debian)
#   PI5_FRAMES  frames replayed per backend (default 10; 0 = the whole 100-frame sample)
#   PI5_CPU     qemu CPU model (default cortex-a76, the Pi 5's core)
#   PI5_OUT     where the result (markdown) is written (default ./pi5-check.md)
#   PI5_PIP_CERT  a CA bundle for pip inside the root (a host behind a TLS-inspecting proxy)
set -euo pipefail

REPO="$(cd "$(dirname "$0")/.." && pwd)"
ROOT="${PI5_ROOT:-/var/tmp/payload-pi5-root}"
MIRROR="${PI5_MIRROR:-http://deb.debian.org/debian}"
FRAMES="${PI5_FRAMES:-10}"
CPU="${PI5_CPU:-cortex-a76}"
OUT="$(realpath -m "${PI5_OUT:-pi5-check.md}")"
WHEEL="${1:-}"

say() { printf '== %s\n' "$*" >&2; }
die() { printf 'pi5_check: error: %s\n' "$*" >&2; exit 2; }

[ "$(id -u)" = 0 ] || die "run as root (debootstrap, chroot and bind mounts need it)"
[ "$(uname -m)" = x86_64 ] || die "meant for an x86-64 host (on a real Pi, follow docs/pi5.md instead)"

# 1. host tools: debootstrap and qemu-user-static from Debian's packages, binfmt_misc for arm64
if ! command -v debootstrap >/dev/null || ! command -v qemu-aarch64-static >/dev/null; then
    say "installing debootstrap qemu-user-static binfmt-support"
    apt-get install -y -q debootstrap qemu-user-static binfmt-support >/dev/null
fi
if [ ! -e /proc/sys/fs/binfmt_misc/register ]; then
    mount -t binfmt_misc binfmt_misc /proc/sys/fs/binfmt_misc
fi
if [ ! -e /proc/sys/fs/binfmt_misc/qemu-aarch64 ]; then
    update-binfmts --enable qemu-aarch64
fi
# without the F flag the kernel looks the interpreter up inside the chroot: put it there
INTERP="$(sed -n 's/^interpreter //p' /proc/sys/fs/binfmt_misc/qemu-aarch64)"
[ -n "$INTERP" ] || die "binfmt_misc has no qemu-aarch64 interpreter"

# 2. the wheel
if [ -z "$WHEEL" ]; then
    PY="${PYTHON:-}"
    [ -n "$PY" ] || { [ -x "$REPO/.venv/bin/python" ] && PY="$REPO/.venv/bin/python"; } || PY=python3
    DIST="$(mktemp -d)"
    say "building the wheel with $PY -m build"
    "$PY" -m build --wheel --outdir "$DIST" "$REPO" >/dev/null
    WHEEL="$(ls "$DIST"/payload-*.whl)"
fi
[ -f "$WHEEL" ] || die "no wheel at $WHEEL"
WHEEL="$(realpath "$WHEEL")"

# 3. the arm64 Debian 12 root (first run only: several minutes under emulation)
if [ ! -x "$ROOT/usr/bin/python3" ]; then
    say "debootstrap arm64 bookworm into $ROOT from $MIRROR"
    rm -rf "$ROOT"
    debootstrap --arch=arm64 --foreign --variant=minbase \
        --include=python3,python3-venv,python3-pip,ca-certificates bookworm "$ROOT" "$MIRROR" >/dev/null
    mkdir -p "$ROOT$(dirname "$INTERP")" "$ROOT/usr/bin"
    cp /usr/bin/qemu-aarch64-static "$ROOT/usr/bin/"
    cp -P "$INTERP" "$ROOT$INTERP" 2>/dev/null || cp /usr/bin/qemu-aarch64-static "$ROOT$INTERP"
    chroot "$ROOT" /debootstrap/debootstrap --second-stage >/dev/null
fi

# 4. mounts, DNS, and a /proc/cpuinfo that looks like a Pi 5's: under qemu-user the guest would
#    read the x86 host's, and LiteRT's CPU detection crashed on it (issue 12)
MOUNTS=()
cleanup() {
    local i
    for ((i = ${#MOUNTS[@]} - 1; i >= 0; i--)); do umount -l "${MOUNTS[$i]}" 2>/dev/null || true; done
}
trap cleanup EXIT
mnt() { mount "$@"; MOUNTS+=("${!#}"); }
mnt -t proc proc "$ROOT/proc"
mnt -t sysfs sys "$ROOT/sys"
mnt --bind /dev "$ROOT/dev"
mnt -t devpts devpts "$ROOT/dev/pts"
cp /etc/resolv.conf "$ROOT/etc/resolv.conf"
PIPCERT=""
if [ -n "${PI5_PIP_CERT:-}" ]; then
    cp "$PI5_PIP_CERT" "$ROOT/tmp/pip-ca.crt"
    PIPCERT=/tmp/pip-ca.crt
fi
CPUINFO="$ROOT/tmp/pi5-cpuinfo"
: >"$CPUINFO"
for n in 0 1 2 3; do
    cat >>"$CPUINFO" <<EOF
processor	: $n
BogoMIPS	: 108.00
Features	: fp asimd evtstrm aes pmull sha1 sha2 crc32 atomics fphp asimdhp cpuid asimdrdm lrcpc dcpop asimddp
CPU implementer	: 0x41
CPU architecture: 8
CPU variant	: 0x4
CPU part	: 0xd0b
CPU revision	: 1

EOF
done
cat >>"$CPUINFO" <<'EOF'
Revision	: d04170
Serial		: 0000000000000000
Model		: Raspberry Pi 5 Model B Rev 1.0
EOF
mnt --bind "$CPUINFO" "$ROOT/proc/cpuinfo"

# 5. install the wheel with [litert] into a venv, as docs/pi5.md does on the board, and run it
mkdir -p "$ROOT/tmp/wheel"
rm -f "$ROOT"/tmp/wheel/*.whl
cp "$WHEEL" "$ROOT/tmp/wheel/"
NAME="$(basename "$WHEEL")"
say "installing $NAME[litert] and running payload (qemu CPU $CPU; slow: everything is emulated)"
set +e
chroot "$ROOT" /usr/bin/env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin HOME=/root LANG=C.UTF-8 \
    QEMU_CPU="$CPU" NAME="$NAME" FRAMES="$FRAMES" ${PIPCERT:+PIP_CERT=$PIPCERT} /bin/bash -s <<'EOS' | tee "$ROOT/tmp/pi5-check.log"
set -uo pipefail
cd /tmp
# a venv from an earlier run is kept (the dependencies take long to install under emulation);
# payload itself is always reinstalled from the given wheel
[ -x /opt/payload/venv/bin/python ] || python3 -m venv /opt/payload/venv || exit 10
/opt/payload/venv/bin/pip install -q --disable-pip-version-check --force-reinstall --no-deps \
    "/tmp/wheel/$NAME" || exit 11
/opt/payload/venv/bin/pip install -q --disable-pip-version-check "/tmp/wheel/$NAME[litert]" || exit 11
P=/opt/payload/venv/bin/payload
echo "machine: $(uname -m); $(. /etc/os-release; echo "$PRETTY_NAME"); $(python3 --version)"
/opt/payload/venv/bin/pip list --format=freeze 2>/dev/null | grep -i -E '^(ai-edge-litert|numpy|opencv-python-headless|payload)=='
$P --version || exit 12
MODEL="$(/opt/payload/venv/bin/python -c 'from payload import paths; print(paths.default_model())')"
echo "bundled model: $MODEL"
$P info "$MODEL" >/tmp/info.txt || exit 13
head -n 20 /tmp/info.txt
MAX=()
[ "$FRAMES" != 0 ] && MAX=(--max-frames "$FRAMES")
status=0
for backend in litert numpy auto; do
    echo "--- payload replay --backend $backend ${MAX[*]}"
    if $P replay --backend "$backend" "${MAX[@]}" --report "/tmp/replay-$backend.json"; then
        echo "replay $backend: ok"
    else
        echo "replay $backend: FAILED (exit $?)"
        status=14
    fi
done
exit $status
EOS
rc=${PIPESTATUS[0]}

# 6. the same root with the host's (x86) /proc/cpuinfo visible, as without step 4: LiteRT may
#    crash there; `auto` must survive that (its child-process probe) and run numpy instead
umount "$ROOT/proc/cpuinfo" && unset 'MOUNTS[${#MOUNTS[@]}-1]'
echo "--- without the Pi 5 /proc/cpuinfo: payload replay --backend auto --max-frames 1" \
    | tee -a "$ROOT/tmp/pi5-check.log"
chroot "$ROOT" /usr/bin/env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin HOME=/root LANG=C.UTF-8 \
    QEMU_CPU="$CPU" /bin/bash -c 'cd /tmp && /opt/payload/venv/bin/payload -v replay --backend auto \
    --max-frames 1 2>&1 | grep -E "not used|running|^model|^frames|error"; echo "exit ${PIPESTATUS[0]}"' \
    | tee -a "$ROOT/tmp/pi5-check.log"
set -e

# 7. the result, for docs/pi5.md
{
    echo "### tools/pi5_check.sh, $(date -u +%Y-%m-%d) ($( [ "$rc" = 0 ] && echo passed || echo "FAILED, exit $rc"))"
    echo
    echo "Host: $(. /etc/os-release; echo "$PRETTY_NAME") $(uname -m), qemu-user-static" \
         "$(dpkg-query -W -f='${Version}' qemu-user-static 2>/dev/null), QEMU_CPU=$CPU, wheel $NAME."
    echo
    echo '```'
    grep -v '^\s*$' "$ROOT/tmp/pi5-check.log" | grep -v 'Created TensorFlow Lite XNNPACK' | tail -n 80
    echo '```'
} >"$OUT"
say "result written to $OUT"
exit "$rc"

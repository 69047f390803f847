#!/usr/bin/env bash
# c5xd as a systemd service on Debian 12 / Raspberry Pi OS (bookworm) and later, in the spirit
# of Moonraker's and KIAUH's install scripts. Run from a checkout, as root:
#
#   sudo scripts/install.sh [--printer-port DEV] [--host ADDR] [--port N]   install, or upgrade
#   sudo scripts/install.sh --uninstall                                      remove, keep state
#
# What it does (running it again upgrades in place and keeps the config):
#   1. a virtualenv at /opt/c5xd (Debian refuses `pip install` into the system Python), with
#      the wheel built from this checkout and its dependencies (binary wheels on x86_64 and
#      aarch64) in it; /opt is outside /home, which the unit's ProtectHome=yes hides
#   2. the system user c5xd in the group dialout (systemd-sysusers, systemd/c5xd.sysusers)
#   3. /etc/c5xd/c5xd.yaml, only if absent: listening on the LAN with a new API key, printed
#      once; readable by root and c5xd only
#   4. the unit /etc/systemd/system/c5xd.service with ExecStart= pointing into the virtualenv,
#      enabled and (re)started; the README beside it for the unit's Documentation=, with
#      the docs/ it links to and the LICENSE
# --uninstall stops and removes the unit, the virtualenv and the docs; it keeps the config
# (/etc/c5xd), the jobs and database (/var/lib/c5xd) and the user, whose files those are.
#
# --root DIR does it all under DIR instead of / (no apt, no systemctl start, nothing outside
# DIR): for tests and for building images. The virtualenv then works where it is, under DIR.
set -euo pipefail

SRC=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
ROOT=""
VENV=/opt/c5xd
PYTHON=${PYTHON:-python3}
HOST=0.0.0.0
PORT=""
PRINTER_PORT=""
UNINSTALL=0
START=1

say() { printf 'c5xd install: %s\n' "$*"; }
die() { printf 'c5xd install: %s\n' "$*" >&2; exit 1; }

while [ $# -gt 0 ]; do
    case "$1" in
        --root) ROOT=${2:?--root needs a directory}; shift 2 ;;
        --venv) VENV=${2:?--venv needs a directory}; shift 2 ;;
        --python) PYTHON=${2:?--python needs a command}; shift 2 ;;
        --host) HOST=${2:?--host needs an address}; shift 2 ;;
        --port) PORT=${2:?--port needs a number}; shift 2 ;;
        --printer-port) PRINTER_PORT=${2:?--printer-port needs a device}; shift 2 ;;
        --no-start) START=0; shift ;;
        --uninstall) UNINSTALL=1; shift ;;
        -h|--help) sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
        *) die "unknown option $1 (see --help)" ;;
    esac
done
[ "$(id -u)" = 0 ] || die "run it as root (sudo $0 $*)"
case "$VENV" in /*) ;; *) die "--venv must be an absolute path, got $VENV" ;; esac
if [ -n "$ROOT" ]; then
    mkdir -p "$ROOT"
    ROOT=$(cd "$ROOT" && pwd)
    START=0
fi

UNIT=/etc/systemd/system/c5xd.service
SYSUSERS=/usr/lib/sysusers.d/c5xd.conf
CONFIG=/etc/c5xd/c5xd.yaml
STATE=/var/lib/c5xd
DOC=/usr/local/share/doc/c5xd/README.md
systemctl_() { if [ -n "$ROOT" ]; then systemctl --root="$ROOT" "$@"; else systemctl "$@"; fi; }

if [ "$UNINSTALL" = 1 ]; then
    if [ -z "$ROOT" ] && systemctl is-active --quiet c5xd 2>/dev/null; then
        systemctl stop c5xd
    fi
    if [ -e "$ROOT$UNIT" ]; then
        systemctl_ disable c5xd >/dev/null 2>&1 || true
    fi
    rm -f "$ROOT$UNIT" "$ROOT$SYSUSERS" "$ROOT$DOC" "$ROOT$(dirname "$DOC")/LICENSE"
    rm -rf "$ROOT$(dirname "$DOC")/docs"
    rmdir "$ROOT$(dirname "$DOC")" 2>/dev/null || true
    rm -rf "$ROOT$VENV"
    [ -n "$ROOT" ] || systemctl daemon-reload
    say "removed the service, $VENV and the unit; kept $CONFIG, $STATE and the user c5xd"
    exit 0
fi

# 1. the virtualenv, with c5xd built from this checkout
if ! "$PYTHON" -c 'import ensurepip, venv' 2>/dev/null; then
    [ -z "$ROOT" ] || die "$PYTHON cannot make a virtualenv: apt-get install python3-venv"
    say "installing python3-venv (Debian keeps venv's pip apart)"
    apt-get update -qq && apt-get install -y -qq python3-venv >/dev/null
fi
"$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 10))' \
    || die "$PYTHON is Python $("$PYTHON" -c 'import platform; print(platform.python_version())'); c5xd needs 3.10 or later"
upgrade=0
[ -x "$ROOT$VENV/bin/c5xd" ] && upgrade=1
[ -x "$ROOT$VENV/bin/python" ] || "$PYTHON" -m venv "$ROOT$VENV"
PIP=("$ROOT$VENV/bin/python" -m pip --disable-pip-version-check -q)
build=$(mktemp -d)
trap 'rm -rf "$build"' EXIT
# built from a copy, so the checkout gets no build/ or egg-info of root's
tar -C "$SRC" --exclude=.git --exclude=build --exclude='*.egg-info' --exclude=__pycache__ \
    --exclude=tests --exclude=benchmarks -cf - . | tar -C "$build" -xf -
"${PIP[@]}" wheel --no-deps -w "$build/dist" "$build" >/dev/null
wheel=$(ls "$build"/dist/c5xd-*.whl)
# --force-reinstall of c5xd alone (same version number, new code); its dependencies upgraded
# only where the new c5xd needs it
"${PIP[@]}" install --upgrade "$wheel"
"${PIP[@]}" install --no-deps --force-reinstall "$wheel"
version=$("$ROOT$VENV/bin/python" -c 'import c5xd; print(c5xd.__version__)')
say "c5xd $version in $VENV"

# 2. the user, in the serial-port group
install -D -m 644 "$SRC/systemd/c5xd.sysusers" "$ROOT$SYSUSERS"
if command -v systemd-sysusers >/dev/null; then
    install -d "$ROOT/etc"
    systemd-sysusers ${ROOT:+--root="$ROOT"} "$ROOT$SYSUSERS"
elif [ -z "$ROOT" ] && ! id c5xd >/dev/null 2>&1; then
    useradd --system --home-dir "$STATE" --shell /usr/sbin/nologin --groups dialout c5xd
fi
group_id=$(awk -F: '$1 == "c5xd" {print $3}' "$ROOT/etc/group")
[ -n "$group_id" ] || die "no group c5xd in $ROOT/etc/group after creating the user"

# 3. the config, only if there is none: an upgrade never touches it
if [ -e "$ROOT$CONFIG" ]; then
    say "kept $CONFIG"
else
    key=$("$ROOT$VENV/bin/python" -c 'import secrets; print(secrets.token_urlsafe(32))')
    if [ -z "$PRINTER_PORT" ]; then
        PRINTER_PORT=$(ls /dev/serial/by-id/* 2>/dev/null | head -n 1 || true)
    fi
    printer=null
    [ -z "$PRINTER_PORT" ] || printer="'$PRINTER_PORT'"
    install -d -m 755 "$ROOT/etc/c5xd"
    umask 027
    cat >"$ROOT$CONFIG" <<EOF
# c5xd, written by scripts/install.sh; every option: $VENV/lib/python*/site-packages/c5xd/bundled/c5xd.yaml
server: {host: $HOST${PORT:+, port: $PORT}}
printer: {port: $printer}   # null: the built-in simulator
machine: e3d-toolchanger                 # \`$VENV/bin/c5x machines\` lists the bundled ones
auth:
  api_keys: ['$key']
EOF
    umask 022
    chown "0:$group_id" "$ROOT$CONFIG"
    chmod 640 "$ROOT$CONFIG"
    say "wrote $CONFIG; its API key (shown this once; it stays in that file):"
    printf '\n    %s\n\n' "$key"
    [ -n "$PRINTER_PORT" ] || say "no printer found under /dev/serial/by-id: c5xd drives its simulator until printer.port is set in $CONFIG"
fi

# the config (new or kept) against this version: a kept one may name an option it dropped
"$ROOT$VENV/bin/python" - "$ROOT$CONFIG" <<'PY' || say "WARNING: fix $CONFIG before starting c5xd (above)"
import sys
from c5xd.config import ConfigError, check_machine, load_config
try:
    check_machine(load_config(sys.argv[1]))
except ConfigError as exc:
    sys.exit(f"c5xd install: {exc}")
PY

# 4. the unit, pointing into the virtualenv, and the README it names with the docs it links to
# (replaced whole, so an upgrade drops a page that was removed)
install -D -m 644 "$SRC/README.md" "$ROOT$DOC"
install -m 644 "$SRC/LICENSE" "$ROOT$(dirname "$DOC")/LICENSE"
rm -rf "$ROOT$(dirname "$DOC")/docs"
install -d "$ROOT$(dirname "$DOC")/docs/images"
install -m 644 "$SRC"/docs/*.md "$ROOT$(dirname "$DOC")/docs/"
install -m 644 "$SRC"/docs/images/*.png "$ROOT$(dirname "$DOC")/docs/images/"
install -d "$ROOT$(dirname "$UNIT")"
sed "s|^ExecStart=/opt/c5xd/bin/c5xd |ExecStart=$VENV/bin/c5xd |" "$SRC/systemd/c5xd.service" >"$ROOT$UNIT"
chmod 644 "$ROOT$UNIT"
[ -n "$ROOT" ] || systemctl daemon-reload
systemctl_ enable c5xd >/dev/null 2>&1 || systemctl_ enable c5xd
if [ "$START" = 1 ]; then
    if [ "$upgrade" = 1 ]; then systemctl restart c5xd; else systemctl start c5xd; fi
    say "c5xd is $(systemctl is-active c5xd): systemctl status c5xd; journalctl -u c5xd -f"
else
    say "unit installed and enabled, not started"
fi
[ "$upgrade" = 1 ] && say "upgraded in place" || say "installed"

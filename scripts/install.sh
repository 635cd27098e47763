#!/usr/bin/env bash
# Installs shimmerlive (editable) into ./.venv; with --dev also the test tools.
#
# On Debian/Ubuntu it also makes sure of the system libraries the control panel needs (Qt's X11
# platform plugin) and the metronome's audio (PortAudio): as root it installs the missing ones
# with apt-get; otherwise it names them and the command to install them, and goes on (the
# panel then says which are missing instead of starting). --no-system skips this step;
# --system-only does only this step.
set -euo pipefail
cd "$(dirname "$0")/.."
extras=""
system=1
python=1
for arg in "$@"; do
    case "$arg" in
        --dev) extras="[dev]" ;;
        --no-system) system=0 ;;
        --system-only) python=0 ;;
        *) echo "install.sh: unknown option $arg (use --dev, --no-system, --system-only)" >&2
           exit 2 ;;
    esac
done

# the libraries Qt's xcb plugin loads (shimmerlive/ui/qt.py lists the same), and PortAudio
SYSTEM_PACKAGES="libxcb-cursor0 libxcb-icccm4 libxcb-keysyms1 libxcb-image0 libxcb-render-util0
libxcb-randr0 libxcb-shape0 libxcb-shm0 libxcb-sync1 libxcb-xfixes0 libxcb-xkb1 libxcb-render0
libxcb-util1 libxcb1 libx11-xcb1 libxkbcommon-x11-0 libxkbcommon0 libegl1 libgl1 libfontconfig1
libglib2.0-0 libdbus-1-3 libportaudio2"

system_packages() {
    if ! command -v dpkg-query >/dev/null 2>&1; then
        echo "install.sh: not a Debian-based system: install Qt 6's X11 libraries" \
            "(libxcb-cursor, -icccm, -keysyms …) and PortAudio with your package manager"
        return 0
    fi
    local missing=""
    for pkg in $SYSTEM_PACKAGES; do
        if ! dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed"; then
            missing="$missing $pkg"
        fi
    done
    missing="${missing# }"
    [ -z "$missing" ] && return 0
    if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
        echo "install.sh: installing the system libraries: $missing"
        # shellcheck disable=SC2086
        if DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends $missing \
            >/dev/null 2>&1 || { apt-get update -q >/dev/null 2>&1 &&
            DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends $missing \
                >/dev/null 2>&1; }; then
            return 0
        fi
        echo "install.sh: apt-get could not install them; the panel and the click need: $missing"
        return 0
    fi
    echo "install.sh: the panel and the metronome click need these system libraries: $missing"
    echo "install.sh: install them with: sudo apt-get install $missing"
}

if [ "$system" = 1 ] && [ "$(uname -s)" = "Linux" ]; then
    system_packages
fi
[ "$python" = 1 ] || exit 0
if [ ! -x .venv/bin/python ]; then
    python3 -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".${extras}"

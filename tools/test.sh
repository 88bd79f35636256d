#!/usr/bin/env bash
# The project's test command (README, .ci/run). Ensures a Vulkan driver is
# present (installs Debian's lavapipe, mesa-vulkan-drivers, when running as
# root and none is found), then runs the whole suite with the GPU required,
# so GPU tests fail instead of skipping when the driver is missing. Formatting
# (cargo fmt --check) and lints (clippy, warnings as errors) are part of it.
set -euo pipefail
cd "$(dirname "$0")/.."

have_vulkan() {
    ls /usr/share/vulkan/icd.d/*.json /etc/vulkan/icd.d/*.json >/dev/null 2>&1 &&
        { ldconfig -p 2>/dev/null | grep -q 'libvulkan\.so\.1' || ls /usr/lib/*/libvulkan.so.1 >/dev/null 2>&1; }
}

if ! have_vulkan; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        echo "tools/test.sh: no Vulkan driver found; installing mesa-vulkan-drivers (lavapipe)"
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq mesa-vulkan-drivers libvulkan1 >/dev/null
    else
        echo "tools/test.sh: no Vulkan driver found. Install one (Debian/Ubuntu: sudo apt-get install mesa-vulkan-drivers libvulkan1)" >&2
        exit 1
    fi
fi

# lavapipe prints a harmless warning without a runtime dir.
if [ -z "${XDG_RUNTIME_DIR:-}" ] || [ ! -d "${XDG_RUNTIME_DIR}" ]; then
    export XDG_RUNTIME_DIR="$(mktemp -d)"
fi
export STA_TFM_REQUIRE_GPU=1

# Formatting and lints first: they are cheap and fail fast.
cargo fmt --check
# The module graph: no import cycle, no module using one above it in the README's code map.
if command -v python3 >/dev/null; then
    python3 tools/module_deps.py >/dev/null
else
    echo "tools/test.sh: no python3; the module graph check (tools/module_deps.py) is skipped" >&2
fi
cargo clippy --all-targets -- -D warnings
cargo build --release --all-targets
cargo test --release

#!/usr/bin/env bash
# Set up everything the project needs, idempotently:
#   1. the Debian packages listed in scripts/apt-packages.txt (with the test extras, also
#      scripts/apt-packages-test.txt unless a Chromium is already there; a failure is
#      only a warning);
#   2. a virtualenv at .venv with the project installed editable (pip install -e).
# Usage: scripts/setup.sh [EXTRAS]     e.g. scripts/setup.sh test  ->  pip install -e ".[test]"
# A second run with nothing changed takes about a second (stamp file .venv/.setup-stamp).
set -euo pipefail

_setup_main() {
    local extras="${1:-}"
    local root
    root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
    cd "$root"

    _say() { echo "setup: $*" >&2; }

    # ---- 1. system packages --------------------------------------------------
    local pkg_list="scripts/apt-packages.txt"
    local -a wanted=() missing=()
    local line
    while IFS= read -r line || [[ -n "$line" ]]; do
        line="${line%%#*}"
        line="${line//[[:space:]]/}"
        [[ -n "$line" ]] && wanted+=("$line")
    done <"$pkg_list"

    if ! command -v dpkg-query >/dev/null 2>&1; then
        _say "not a Debian system (no dpkg-query): make sure the equivalents of these are installed: ${wanted[*]}"
    else
        local pkg
        for pkg in "${wanted[@]}"; do
            if ! dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed"; then
                missing+=("$pkg")
            fi
        done
        if ((${#missing[@]} == 0)); then
            _say "system packages present"
        elif [[ "$(id -u)" == 0 ]]; then
            _say "installing system packages: ${missing[*]}"
            apt-get update -qq >&2
            DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >&2
        elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
            _say "installing system packages with sudo: ${missing[*]}"
            sudo -n apt-get update -qq >&2
            sudo -n env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >&2
        else
            _say "missing system packages (continuing; they may be installed under other names). To install them run:"
            echo "sudo apt-get install -y ${missing[*]}" >&2
        fi
    fi

    # ---- 1b. test-only system packages (scripts/apt-packages-test.txt) ---------
    # The browser of the end-to-end test. Not needed to run the app, so a failure to install
    # it is a warning, never a stop: the browser test then skips, except in CI (.ci/run sets
    # APP_BROWSER_TEST_REQUIRED), where it fails. A Chromium already present anywhere
    # app/browser.py looks ($CHROMIUM, the usual paths, PATH) is used as it is.
    if [[ ",$extras," == *",test,"* && -f scripts/apt-packages-test.txt ]]; then
        local browser=""
        if [[ -n "${CHROMIUM:-}" ]]; then
            browser="$CHROMIUM"
        else
            local cand
            for cand in /usr/bin/chromium /usr/bin/chromium-browser /snap/bin/chromium \
                        /usr/bin/google-chrome /usr/bin/google-chrome-stable; do
                [[ -x "$cand" ]] && { browser="$cand"; break; }
            done
            [[ -z "$browser" ]] && browser="$(command -v chromium chromium-browser google-chrome 2>/dev/null | head -n1 || true)"
        fi
        if [[ -n "$browser" ]]; then
            _say "browser for the end-to-end test: $browser"
        elif command -v dpkg-query >/dev/null 2>&1; then
            local -a test_missing=()
            while IFS= read -r line || [[ -n "$line" ]]; do
                line="${line%%#*}"
                line="${line//[[:space:]]/}"
                if [[ -n "$line" ]] && ! dpkg-query -W -f='${Status}' "$line" 2>/dev/null | grep -q "install ok installed"; then
                    test_missing+=("$line")
                fi
            done <scripts/apt-packages-test.txt
            if ((${#test_missing[@]} > 0)); then
                local sudo_cmd=()
                [[ "$(id -u)" != 0 ]] && sudo_cmd=(sudo -n)
                if [[ "$(id -u)" == 0 ]] || { command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; }; then
                    _say "installing test packages: ${test_missing[*]}"
                    if ! { "${sudo_cmd[@]}" apt-get update -qq >&2 &&
                           "${sudo_cmd[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${test_missing[@]}" >&2; }; then
                        _say "could not install ${test_missing[*]}; the browser test will skip (and fail in CI); or set CHROMIUM=/path/to/chromium"
                    fi
                else
                    _say "missing test packages (the browser test will skip, and fail in CI; or set CHROMIUM=/path/to/chromium). To install them run:"
                    echo "sudo apt-get install -y ${test_missing[*]}" >&2
                fi
            fi
        else
            _say "no Chromium found: the browser test will skip (and fail in CI); set CHROMIUM=/path/to/chromium"
        fi
    fi

    # ---- 2. Python virtualenv + editable install ------------------------------
    if [[ ! -x .venv/bin/python ]]; then
        _say "creating .venv"
        if ! python3 -m venv .venv; then
            echo "setup: could not create .venv: install venv support first (Debian/Ubuntu: sudo apt-get install -y python3-venv)" >&2
            rm -rf .venv
            exit 1
        fi
    fi

    local spec="."
    [[ -n "$extras" ]] && spec=".[$extras]"
    # The stamp holds the hash of pyproject.toml on its first line, then one line per
    # extras set installed against it, so that alternating ./run.sh and ./test.sh
    # does not reinstall each time. Any install with extras also covers the plain install.
    local stamp=".venv/.setup-stamp" base want up_to_date=0
    base="$(sha256sum pyproject.toml | cut -d' ' -f1)"
    want="$(printf '%s\nextras=%s\n' "$base" "$extras" | sha256sum | cut -d' ' -f1)"
    if [[ -f "$stamp" && "$(head -n1 "$stamp")" == "$base" ]]; then
        if grep -qxF "$want" "$stamp" || [[ -z "$extras" && "$(wc -l <"$stamp")" -ge 2 ]]; then
            up_to_date=1
        fi
    fi
    if ((up_to_date)); then
        _say "python environment up to date (.venv, pip install -e \"$spec\")"
    else
        _say "upgrading pip"
        .venv/bin/python -m pip install --quiet --upgrade pip
        _say "pip install -e \"$spec\" (into .venv)"
        .venv/bin/python -m pip install --quiet -e "$spec"
        if [[ ! -f "$stamp" || "$(head -n1 "$stamp")" != "$base" ]]; then
            echo "$base" >"$stamp"
        fi
        echo "$want" >>"$stamp"
        _say "done"
    fi

    # ---- 3. the tracker's compiled loops ---------------------------------------
    # numba compiles tracker/kernels.py at its first use (about 15 s) and caches the result
    # in tracker/__pycache__: do it now, once, and again whenever kernels.py is newer
    local cached
    cached="$(ls -t tracker/__pycache__/kernels.*.nbi 2>/dev/null | head -n1 || true)"
    if [[ -z "$cached" || tracker/kernels.py -nt "$cached" ]]; then
        _say "compiling the tracker's inner loops (once, about 15 s)"
        if ! PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-egl}" .venv/bin/python -m tracker.warmup >&2; then
            _say "warning: the warm-up failed; the tracker will compile its loops at its first frame"
        fi
    fi
}

_setup_main "$@"
unset -f _setup_main _say

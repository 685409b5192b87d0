#!/usr/bin/env bash
# Set up mill-ident from a fresh clone: the Debian packages it needs, a virtual environment .venv in
# the repository, and the project installed into it (README's two commands call this script).
#
#   scripts/setup.sh          the workbench: .venv with `pip install -e .`
#   scripts/setup.sh --test   and the test set-up: `pip install -e ".[test]"`, plus the Debian packages
#                             the report tests drive: chromium, poppler-utils (pdftoppm, pdftotext),
#                             fonts-noto-cjk (the PDF report's CJK fallback)
#
# Environment: PYTHON, the interpreter that makes .venv (default python3; e.g. PYTHON=/usr/bin/python3
# for Debian's own); VENV, the environment's folder (default .venv). A .venv whose python and pip work
# is reused; one that does not (an earlier attempt without python3-venv) is made again.
# On a stock Debian/Ubuntu python, `pip install` outside a virtual environment is refused (PEP 668)
# and `python3 -m venv` needs the package python3-venv: both are taken care of here. Missing Debian
# packages are installed with apt-get, through sudo when not root; nothing is installed when all are there.
set -euo pipefail
cd "$(dirname "$0")/.."

python=${PYTHON:-python3}
venv=${VENV:-.venv}
extras=""
case "${1:-}" in
  "") ;;
  --test) extras="[test]" ;;
  *) echo "usage: scripts/setup.sh [--test]" >&2; exit 2 ;;
esac

as_root() {
  if [[ $(id -u) -eq 0 ]]; then "$@"; else sudo "$@"; fi
}

installed() {  # installed PACKAGE: true when the Debian package is installed
  [[ $(dpkg-query -W -f='${Status}' "$1" 2>/dev/null) == "install ok installed" ]]
}

apt_install() {  # apt_install PACKAGE...: install the Debian packages among them that are missing
  local missing=() package
  for package in "$@"; do
    installed "$package" || missing+=("$package")
  done
  [[ ${#missing[@]} -eq 0 ]] && return 0
  if ! command -v apt-get >/dev/null 2>&1; then
    echo "setup: missing system packages ${missing[*]} and no apt-get to install them; install them by hand" >&2
    exit 1
  fi
  echo "setup: installing ${missing[*]} (apt-get)" >&2
  as_root env DEBIAN_FRONTEND=noninteractive apt-get update -qq
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
}

venv_works() {  # the environment exists and its pip runs
  [[ -x $venv/bin/python ]] && "$venv/bin/python" -m pip --version >/dev/null 2>&1
}

if ! venv_works; then
  rm -rf "$venv"
  if ! "$python" -m venv "$venv" >/dev/null 2>&1; then
    # Debian and Ubuntu ship venv's ensurepip in a package of its own, for the interpreter's version
    rm -rf "$venv"
    version=$("$python" -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')
    apt_install python3-venv "python$version-venv"
    "$python" -m venv "$venv"
  fi
fi

if [[ -n $extras ]]; then
  apt_install chromium poppler-utils fonts-noto-cjk
fi

"$venv/bin/python" -m pip install -q -e ".$extras"
echo "setup: $venv ready ($("$venv/bin/python" --version), mill-ident installed${extras:+ with its test tools})" >&2

#!/usr/bin/env bash
# SPDX-License-Identifier: Apache-2.0
# Assemble an ONNX Runtime SDK tree (include/ + lib/) for the C++ build, from registries only:
#   - the shared library from the PyPI `onnxruntime` wheel installed in the venv
#     (onnxruntime/capi/libonnxruntime.so.1.*), so the C++ core and onnxruntime-python share one copy;
#   - the C/C++ headers from Debian 13's `libonnxruntime-dev`, fetched with `apt-get download`
#     through a temporary source list of our own (the system's apt configuration is not touched).
# The ORT C API is versioned (OrtApiBase::GetApi(ORT_API_VERSION)), so headers older than the
# library are fine. Usage: fetch-onnxruntime.sh VENV_PYTHON DEST
set -euo pipefail
py=${1:?usage: fetch-onnxruntime.sh VENV_PYTHON DEST}
dest=${2:?usage: fetch-onnxruntime.sh VENV_PYTHON DEST}
suite=${HMDTRACK_ORT_HEADERS_SUITE:-trixie}

capi=$("$py" -c 'import onnxruntime, os; print(os.path.join(os.path.dirname(onnxruntime.__file__), "capi"))')
lib=$(ls "$capi"/libonnxruntime.so.1.* 2>/dev/null | head -n 1 || true)
[[ -n $lib ]] || { echo "fetch-onnxruntime: no libonnxruntime.so.1.* in $capi (is the onnxruntime wheel installed?)" >&2; exit 1; }

mkdir -p "$dest/lib"
ln -sf "$lib" "$dest/lib/libonnxruntime.so"
ln -sf "$lib" "$dest/lib/libonnxruntime.so.1"

if [[ -f $dest/include/onnxruntime_c_api.h ]]; then
  exit 0
fi

# Mirror: the one the system already uses (first URI of its Debian sources), so nothing is hard-coded.
mirror=""
if [[ -f /etc/apt/sources.list.d/debian.sources ]]; then
  mirror=$(awk '/^URIs:/ {print $2; exit}' /etc/apt/sources.list.d/debian.sources)
fi
if [[ -z $mirror && -f /etc/apt/sources.list ]]; then
  mirror=$(awk '$1 == "deb" && $0 !~ /security/ {for (i = 2; i <= NF; i++) if ($i ~ /^[a-z]+:\/\//) {print $i; exit}}' /etc/apt/sources.list)
fi
[[ -n $mirror ]] || { echo "fetch-onnxruntime: cannot find a Debian mirror in /etc/apt; set ONNXRUNTIME_ROOT to an ONNX Runtime SDK instead" >&2; exit 1; }

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
mkdir -p "$tmp/lists/partial" "$tmp/cache/archives/partial"
keyring=/usr/share/keyrings/debian-archive-keyring.gpg
echo "deb [signed-by=$keyring] $mirror $suite main" > "$tmp/sources.list"
apt_opts=(-o "Dir::Etc::SourceList=$tmp/sources.list" -o "Dir::Etc::SourceParts=/dev/null"
          -o "Dir::State::Lists=$tmp/lists" -o "Dir::Cache=$tmp/cache" -o "Debug::NoLocking=1"
          -o "APT::Get::List-Cleanup=0" -o "APT::Sandbox::User=root")
apt-get "${apt_opts[@]}" -qq update
(cd "$tmp" && apt-get "${apt_opts[@]}" -qq download libonnxruntime-dev)
deb=$(ls "$tmp"/libonnxruntime-dev_*.deb)
dpkg -x "$deb" "$tmp/x"
hdr=$(dirname "$(find "$tmp/x" -name onnxruntime_c_api.h | head -n 1)")
[[ -d $hdr ]] || { echo "fetch-onnxruntime: $deb has no onnxruntime_c_api.h" >&2; exit 1; }
mkdir -p "$dest/include"
cp -r "$hdr"/. "$dest/include/"
basename "$deb" > "$dest/include/HEADERS_FROM"

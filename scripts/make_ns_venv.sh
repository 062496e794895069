#!/usr/bin/env bash
# Build the venv that holds nerfstudio 1.1.5, whose dataparsers `conmax3d check`
# runs on exported folders (--ns-python or CONMAX3D_NS_PYTHON; tests/outputs/test_real_parsers.py).
#
#   bash scripts/make_ns_venv.sh [VENV]      (default .venv-ns)
#   export CONMAX3D_NS_PYTHON=$PWD/.venv-ns/bin/python
#
# nerfstudio is installed without its dependencies (they pin old torch, gsplat, open3d,
# and a CUDA toolchain that the parsers never use); scripts/ns-requirements.txt pins the
# imports the dataparsers need, as frozen from a working venv. CPU torch keeps it small.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=${1:-.venv-ns}
python3 -m venv "$venv"
# Pinned as scripts/install.sh pins it: the CPU build (2.13.0+cpu) where pip's wheel folder
# or index offers it (PIP_EXTRA_INDEX_URL=https://download.pytorch.org/whl/cpu elsewhere).
"$venv/bin/pip" install --quiet "torch==2.13.0"
"$venv/bin/pip" install --quiet --no-deps -r scripts/ns-requirements.txt
"$venv/bin/python" -c "
from nerfstudio.data.dataparsers.nerfstudio_dataparser import NerfstudioDataParserConfig
from nerfstudio.data.dataparsers.colmap_dataparser import ColmapDataParserConfig
import nerfstudio, torch
print('nerfstudio parsers import; torch', torch.__version__)
"
echo "export CONMAX3D_NS_PYTHON=$(cd "$venv" && pwd)/bin/python"

"""The sandbox server's entry script: ``python -I -B server.py JOB RESULTS`` (run as a file, never imported).

It loads this folder as a stand-alone package named ``orso_sandbox``, so the sandbox process imports
torch and the sandbox's own modules only: never the ``orso_warp`` package (Warp, the simulator, the env).
"""

import importlib.util
import sys
from pathlib import Path


def _load_sandbox():
    here = Path(__file__).resolve().parent
    spec = importlib.util.spec_from_file_location("orso_sandbox", here / "__init__.py",
                                                  submodule_search_locations=[str(here)])  # fmt: skip
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["orso_sandbox"] = module
    spec.loader.exec_module(module)
    return module


if __name__ == "__main__":
    _load_sandbox().isolation.serve(Path(sys.argv[1]), Path(sys.argv[2]))

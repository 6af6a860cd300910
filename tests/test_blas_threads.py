"""numpy's BLAS runs on one thread for real-time work (renderer/__init__.py): checked with
threadpoolctl, the second reader of the thread count."""
from __future__ import annotations

import subprocess
import sys


def test_the_renderer_limits_numpys_blas_to_one_thread():
    code = ("import numpy, threadpoolctl; from renderer.blas_threads import limit_blas_threads; "
            "limit_blas_threads(); "
            "print([i['num_threads'] for i in threadpoolctl.threadpool_info() if i['user_api'] == 'blas'])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={"PATH": "/usr/bin:/bin", "NEUCOMP_BLAS_THREADS": "1"}).stdout
    assert out.strip() == "[1]"
    code2 = "import renderer, numpy, threadpoolctl; print([i['num_threads'] for i in threadpoolctl.threadpool_info() if i['user_api'] == 'blas'])"
    out2 = subprocess.run([sys.executable, "-c", code2], capture_output=True, text=True, check=True,
                          env={"PATH": "/usr/bin:/bin"}).stdout
    assert out2.strip() == "[1]"                 # renderer first: OPENBLAS_NUM_THREADS before numpy loads

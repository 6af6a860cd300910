"""Usage: .venv/bin/python training/slim_checkpoint.py FROM.pt TO.pt

Writes TO.pt: FROM.pt's networks with the shadow and reflection U-Nets'
full-resolution 3x3 convolutions turned into 1x1 ones (nets.slim), ready for
'neucomp train --out' in TO.pt's folder to fine-tune.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nets.slim import slim_checkpoint  # noqa: E402

if len(sys.argv) != 3:
    sys.exit(__doc__)
arch = slim_checkpoint(sys.argv[1], sys.argv[2])
print(f"wrote {sys.argv[2]}: shadow and reflection full_res_kernel "
      f"{arch['shadow']['full_res_kernel']}, {arch['reflection']['full_res_kernel']}")

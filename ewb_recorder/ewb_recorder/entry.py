"""Console-script entry of the recorder (``ewb-recorder``): see ewb_runtime.entry.

A bag that cannot be started (the path exists, too little space) is exit code 1 with one line.
"""

import sys

from ewb_runtime.entry import run


def recorder() -> None:
    from ewb_recorder.bag import BagError
    try:
        run('ewb_recorder.recorder_node', 'RecorderNode')
    except BagError as exc:
        print(f'ewb-recorder: {exc}', file=sys.stderr)
        sys.exit(1)

"""Console-script entries of the recorder (``ewb-recorder``) and the live view (``ewb-live``):
see ewb_runtime.entry.

A bag that cannot be started (the path exists, too little space) is exit code 1 with one line;
a live view that cannot listen on its port is exit code 2 with one line.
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


def live() -> None:
    run('ewb_recorder.live_node', 'LiveNode')

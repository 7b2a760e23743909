"""calli: rewrite calligraphy.

The pipeline is decompose → refine → render → calibrate → write. Each stage reads and writes the
versioned files in :mod:`calli.formats`; :mod:`calli.pipeline` is the Python twin of the shell pipe.
Importing this package is cheap: torch, cv2, tianshou and rerun load only inside the stages.
"""

__version__ = "0.1.0"

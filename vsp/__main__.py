"""``python -m vsp``."""

from vsp.cli import console_main

if __name__ == "__main__":  # not when a spawned process (world, recorder) re-imports the main module
    console_main()

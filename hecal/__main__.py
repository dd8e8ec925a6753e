"""``python -m hecal``: the hecal command line."""

from hecal.cli import main

if __name__ == "__main__":
    main()

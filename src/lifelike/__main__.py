"""``python -m lifelike``: the same command line as ``lifelike``."""

from lifelike.cli import main

if __name__ == "__main__":
    main()

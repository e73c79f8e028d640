"""``python -m nurbs_env.bench [NAME [options]]``: an alias of ``python -m nurbs_env.benchmarks``."""

if __name__ == "__main__":
    import sys

    from .benchmarks import main

    sys.exit(main(prog="python -m nurbs_env.bench"))

"""Benchmarks: `python -m bench [SECTION ...]` (`make bench`); each prints its tables."""


def print_table(title: str, header: list[str], rows: list[list[object]]) -> None:
    """A benchmark table as aligned plain text under a `## title` line (every section prints this way)."""
    print(f"\n## {title}")
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows, strict=False)]
    print("  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)))
    for r in rows:
        print("  ".join(str(x).ljust(w) for x, w in zip(r, widths, strict=True)))

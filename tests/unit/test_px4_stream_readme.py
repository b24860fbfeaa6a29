"""The README's Streams tables are the stream table in px4_streams.py (rates and declined
reasons), so the documentation cannot drift from what the links send."""

from __future__ import annotations

import re
from pathlib import Path

from tiltrotor_sitl.mavlink import px4_streams as t

README = Path(__file__).resolve().parents[2] / "README.md"


def _section() -> str:
    text = README.read_text()
    return text[text.index("### Streams\n"):text.index("\n## Using it with ")]


def test_readme_rate_table_is_the_profiles():
    rows = re.findall(r"^\| ([A-Z0-9_]+) \| ([0-9.\-]+) \| ([0-9.\-]+) \|$", _section(), re.M)
    doc = {n: (g, a) for n, g, a in rows}
    gcs, api = t.profile_rates_by_name("gcs"), t.profile_rates_by_name("api")
    want = {n: (f"{gcs[n]:g}" if n in gcs else "-", f"{api[n]:g}" if n in api else "-") for n in set(gcs) | set(api)}
    assert doc == want


def test_readme_declined_table_is_the_declined_dictionary():
    rows = dict(re.findall(r"^\| ([A-Z0-9_]+) \| ([^|]*[a-z][^|]*) \|$", _section(), re.M))
    assert rows == t.DECLINED

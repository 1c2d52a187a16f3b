"""What ``hqsym prove`` checks a run against, written by ``hqsym prove --record``
(hqsym.tools.prove.gate.record_source): do not edit by hand. ADMITS: sha256 of each
accepted admit's normalised text -> its id (gate.generator_admits); COVERAGE:
entry/precision -> the statement coverage [%] recorded for DESIGN; SCOPE: each
externally visible function (hqsym's names) -> the entries that reached it, FILES its
file; ENTRIES: the recorded entry points."""

from __future__ import annotations

import json
from typing import Any

RECORD: dict[str, Any] = json.loads("""
{
 "admits": {
  "587eef4084dca4605312f324a5c7ac361de74f8aa8dbb343ea8f54e1f63b7bfa": "tanh-large-double",
  "8988072e0cd07b3ccf0f11040f13e88e970077533e6d935e0e030b46e9a795ed": "tanh-small-float32",
  "89fb35034289109e9dc9692886c8f4be86850c6ca69ff7c80d68113d66afaa88": "unit-quaternion",
  "971f82f427c1ef7b4d286ff64a8dc6c481ac555f30546d5918b171cae155d465": "tanh-cell-float32",
  "ade5b38d620a4da92b53a125c071e1af73be7e03636a9995b3cc14f9c8f60350": "tanh-small-double",
  "b00738e97de32c710c5530263bf3cdb95d023bbb702b540160887bed3bff4005": "tanh-cell-double",
  "d1bf11e94336fce58ce7ab506c74756798fd29d41bcd941dc3059c970af2b834": "tanh-large-float32"
 },
 "coverage": {},
 "design": "",
 "entries": [],
 "files": {},
 "scope": {}
}
""")
DESIGN: str = RECORD["design"]
ADMITS: dict[str, str] = RECORD["admits"]
COVERAGE: dict[str, float] = RECORD["coverage"]
SCOPE: dict[str, list[str]] = RECORD["scope"]
FILES: dict[str, str] = RECORD["files"]
ENTRIES: list[str] = RECORD["entries"]

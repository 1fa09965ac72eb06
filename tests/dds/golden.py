"""Writes the CDR bytes cyclonedds gives the sample messages of egonav_idl.py (XCDR1, little
endian, with the 4-byte encapsulation header) into crates/egonav-dds/tests/golden/, for the Rust
round-trip tests. Run from the repository root: python3 tests/dds/golden.py"""
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))
import egonav_idl as m  # noqa: E402

out = os.path.join("crates", "egonav-dds", "tests", "golden")
os.makedirs(out, exist_ok=True)
for name, msg in [("request", m.sample_request()), ("low_state", m.sample_low_state()),
                  ("odometry", m.sample_odometry()), ("image", m.sample_image())]:
    data = msg.serialize(use_version_2=False)
    with open(os.path.join(out, name + ".cdr"), "wb") as f:
        f.write(data)
    print(name, len(data), data[:4].hex())

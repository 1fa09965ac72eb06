"""A DDS peer we did not write (Eclipse Cyclone DDS, the `cyclonedds` Python package) drives
`egonav sim serve`: it sends SET_VELOCITY requests on rt/api/sport/request with Unitree's IDL,
reads the answers, LowState and odometry, and checks that the served robot walked forward.

Loopback only: CYCLONEDDS_URI below allows no multicast, uses 127.0.0.1 and finds the bench by
unicast (Peers). Exits 0 on success, 1 on failure, 77 when cyclonedds is not installed.

Usage: python3 tests/dds/interop.py DOMAIN
"""
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))

try:
    from cyclonedds.core import Policy, Qos
    from cyclonedds.domain import Domain, DomainParticipant
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration
except ImportError:
    print("cyclonedds is not installed (python3 -m pip install cyclonedds==11.0.1)")
    sys.exit(77)

import egonav_idl as m  # noqa: E402

CONFIG = """<CycloneDDS><Domain id="any">
  <General><Interfaces><NetworkInterface address="127.0.0.1"/></Interfaces>
    <AllowMulticast>false</AllowMulticast></General>
  <Discovery><ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>20</MaxAutoParticipantIndex>
    <Peers><Peer address="127.0.0.1"/></Peers></Discovery>
</Domain></CycloneDDS>"""


def main():
    domain_id = int(sys.argv[1])
    domain = Domain(domain_id, CONFIG)
    dp = DomainParticipant(domain_id)
    # Cyclone's default data representation: for these @final types it writes XCDR1 (plain CDR),
    # which is what rustdds reads (and what Unitree's robots, on Cyclone too, send).
    reliable = Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(8))
    sensors = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(4))
    req_w = DataWriter(dp, Topic(dp, "rt/api/sport/request", m.Request_, qos=reliable), qos=reliable)
    resp_r = DataReader(dp, Topic(dp, "rt/api/sport/response", m.Response_, qos=reliable), qos=reliable)
    state_r = DataReader(dp, Topic(dp, "rt/lowstate", m.LowState_, qos=sensors), qos=sensors)
    odom_r = DataReader(dp, Topic(dp, "rt/odom", m.Odometry_, qos=sensors), qos=sensors)

    states, responses, xs = [], {}, []
    sent_ids = []
    deadline = time.time() + 60.0
    # Wait for the served robot's state: discovery by unicast.
    while not states and time.time() < deadline:
        states += state_r.take(N=16)
        time.sleep(0.05)
    if not states:
        print("FAIL: no LowState from the served robot")
        return 1
    print(f"LowState: mode_machine {states[-1].mode_machine}, tick {states[-1].tick}")
    # Walk forward at 0.5 m/s for 3 s (commands at 10 Hz, each held 0.15 s), then stop.
    start = time.time()
    i = 0
    while time.time() - start < 3.0:
        i += 1
        rid = 1_000_000 + i
        param = json.dumps({"velocity": [0.5, 0.0, 0.0], "duration": 0.15})
        req = m.Request_(header=m.RequestHeader_(identity=m.RequestIdentity_(id=rid, api_id=7105),
                                                 lease=m.RequestLease_(id=0),
                                                 policy=m.RequestPolicy_(priority=0, noreply=False)),
                         parameter=param, binary=[])
        req_w.write(req)
        sent_ids.append(rid)
        for r in resp_r.take(N=32):
            responses[r.header.identity.id] = r.header.status.code
        states += state_r.take(N=32)
        xs += [(o.pose.pose.position.x, o.pose.pose.position.y) for o in odom_r.take(N=32)]
        time.sleep(0.1)
    time.sleep(0.5)
    for r in resp_r.take(N=64):
        responses[r.header.identity.id] = r.header.status.code
    xs += [(o.pose.pose.position.x, o.pose.pose.position.y) for o in odom_r.take(N=64)]
    answered = [rid for rid in sent_ids if rid in responses]
    print(f"sent {len(sent_ids)} SET_VELOCITY, {len(answered)} answered "
          f"(codes {sorted(set(responses.values()))}), {len(states)} LowState, {len(xs)} odometry")
    if len(answered) < len(sent_ids) // 2 or any(responses[r] != 0 for r in answered):
        print("FAIL: the requests were not answered with code 0")
        return 1
    walked = ((xs[-1][0] - xs[0][0]) ** 2 + (xs[-1][1] - xs[0][1]) ** 2) ** 0.5 if len(xs) >= 2 else 0.0
    if walked < 0.3:
        print(f"FAIL: the robot did not walk: {xs[:1]} -> {xs[-1:]}")
        return 1
    print(f"OK: the served robot walked {walked:.2f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())

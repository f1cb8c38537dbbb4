#!/usr/bin/env python3
"""Writes deploy/zenoh/router.json5 (listening on every interface, for a
container network) and deploy/zenoh/host/router.json5 (on the host's
loopback only, for compose.host.yaml): the router's authentication and its
access-control rules per role, for a city of REGIONS regions (default 5).

    python3 deploy/acl.py [REGIONS]
"""
import json
import pathlib
import sys

REGIONS = int(sys.argv[1]) if len(sys.argv) > 1 else 5
ZENOH = pathlib.Path(__file__).resolve().parent / "zenoh"
ALL_MESSAGES = ["put", "delete", "declare_subscriber", "query", "reply",
                "declare_queryable", "liveliness_token", "liveliness_query",
                "declare_liveliness_subscriber"]


def rule(rule_id, flow, messages, keys, comment=None):
    return comment, {"id": rule_id, "flows": [flow], "messages": messages,
                     "permission": "allow", "key_exprs": keys}


def role(name, publishes, hears, token, comment):
    # A role that publishes nothing (the dashboard) gets no put rule at all:
    # with default_permission "deny", every put of its is refused.
    rules = [rule(name, "ingress", ["put"], publishes, comment)] if publishes else []
    hears_comment = None if publishes else comment
    return name, rules + [
        rule(f"{name}-hears", "ingress", ["declare_subscriber"], hears, hears_comment),
        rule(f"{name}-alive", "ingress", ["liveliness_token"], [token]),
    ]


roles = [role("fleet",
              ["amod/*/clock", "amod/*/forecast", "amod/*/requests", "amod/*/region/*/vehicles"],
              ["amod/*/region/*/targets", "amod/*/lp/targets", "amod/*/rejections/*/*"],
              "amod/*/alive/fleet/*",
              "Only the fleet publishes the clock, the forecast, request events and snapshots.")]
for r in range(REGIONS):
    roles.append(role(f"region-{r}",
                      [f"amod/*/region/{r}/targets", f"amod/*/region/{r}/report",
                       f"amod/*/rejections/coverage/{r}", f"amod/*/rejections/coverage/{r}-warmup"],
                      ["amod/*/clock", f"amod/*/region/{r}/vehicles", "amod/*/requests", "amod/*/plan"],
                      f"amod/*/alive/coverage/{r}",
                      f"Only region node {r} publishes region {r}'s targets and report."))
roles.append(role("deepc", ["amod/*/plan", "amod/*/rejections/deepc/*"],
                  ["amod/*/clock", "amod/*/region/*/report", "amod/*/forecast"],
                  "amod/*/alive/deepc/*", "Only the planner publishes the plan."))
roles.append(role("lp", ["amod/*/lp/targets", "amod/*/rejections/lp/*"],
                  ["amod/*/clock", "amod/*/region/*/vehicles", "amod/*/requests"],
                  "amod/*/alive/lp/*", "Only the LP node publishes LP targets."))
roles.append(role("dashboard", [],
                  ["amod/*/clock", "amod/*/region/*/vehicles", "amod/*/requests",
                   "amod/*/region/*/report", "amod/*/plan", "amod/*/region/*/targets",
                   "amod/*/lp/targets", "amod/*/rejections/*/*"],
                  "amod/*/alive/dashboard/*",
                  "The dashboard only listens: it may subscribe to everything, publish nothing."))

shared = [
    rule("deliver", "egress", ALL_MESSAGES, ["amod/**"],
         "Whatever was let in may reach every client: the checks are at the door."),
    rule("watch-liveliness", "ingress", ["liveliness_query", "declare_liveliness_subscriber"],
         ["amod/*/alive/**"], "Every service may see who is alive."),
]
users = [name for name, _ in roles]
j = json.dumps
lines = [f"""// The Zenoh router of an amod deployment (amod-router -c router.json5, or
// zenohd -c router.json5: the same file). Every amod service is a client of
// it. It requires user/password authentication (the dictionary made by
// deploy/credentials.sh; a client without a known user and password is
// refused at the door) and enforces access control per role: only the
// fleet publishes the clock, snapshots and events, only region node r
// region/r/targets and region/r/report, only the planner the plan, only the
// LP node lp/targets, the dashboard nothing; each role subscribes only to
// what it reads. See
// deploy/README.md, "What the deployment protects against".
//
// Written by deploy/acl.py for {REGIONS} regions: run it again for another
// number of regions, never edit by hand.
{{
  mode: "router",
  listen: {{
    endpoints: ["LISTEN"],
  }},
  // Peers are found through this router, not by scouting or gossip.
  scouting: {{
    multicast: {{ enabled: false }},
    gossip: {{ enabled: false }},
  }},
  transport: {{
    auth: {{
      usrpwd: {{
        // In the containers; amod-router --dictionary FILE replaces it.
        dictionary_file: "/run/amod/secrets/dictionary.txt",
      }},
    }},
  }},
  access_control: {{
    enabled: true,
    default_permission: "deny",
    rules: ["""]
for comment, r in shared + [x for _, rs in roles for x in rs]:
    if comment:
        lines.append(f"      // {comment}")
    lines.append(f"      {{ id: {j(r['id'])}, flows: {j(r['flows'])}, messages: {j(r['messages'])}, "
                 f"permission: \"allow\", key_exprs: {j(r['key_exprs'])} }},")
lines.append("    ],")
lines.append("    subjects: [")
lines += [f"      {{ id: {j(u)}, usernames: [{j(u)}] }}," for u in users]
lines.append("    ],")
lines.append("    policies: [")
lines.append(f"      {{ rules: [\"deliver\", \"watch-liveliness\"], subjects: {j(users)} }},")
for name, rs in roles:
    lines.append(f"      {{ rules: {j([r['id'] for _, r in rs])}, subjects: [{j(name)}] }},")
lines += ["    ],", "  },", "}"]
text = "\n".join(lines) + "\n"
for out, listen in ((ZENOH / "router.json5", "tcp/0.0.0.0:7447"),
                    (ZENOH / "host" / "router.json5", "tcp/127.0.0.1:7447")):
    out.parent.mkdir(exist_ok=True)
    out.write_text(text.replace('"LISTEN"', json.dumps(listen)))
    print(f"wrote {out} ({len(users)} users, listening on {listen})")

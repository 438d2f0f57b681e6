#!/usr/bin/env python3
"""Checks the man pages in docs/man/ and the bash completion against the
programs' --help, so that neither can drift from the code: every flag a
--help prints is an item of the page's section for that command and every
item is printed by --help; the same for the CLI's commands, the
METROFARM_* environment variables and the exit statuses. Each page must
format without a groff warning, its version must be the program's, and the
completion must offer each command's flags and no others.

usage: check_man.py SOURCE_DIR METROFARM_BIN COORDINATOR_BIN WORKER_BIN"""
import os
import re
import subprocess
import sys

failures = []
FLAG = re.compile(r"(?<![\w-])--?[a-zA-Z][\w-]*")
ENV = re.compile(r"\bMETROFARM_[A-Z_]+\b")


def check(cond, what, detail=""):
    print(("ok   " if cond else "FAIL ") + what + ("" if cond else ": " + detail))
    if not cond:
        failures.append(what)


def same(what, from_help, from_page):
    from_help, from_page = set(from_help), set(from_page)
    detail = "only in --help: %s; only in the page: %s" % (
        sorted(from_help - from_page) or "-", sorted(from_page - from_help) or "-")
    check(from_help == from_page, what, detail)


def run(argv):
    r = subprocess.run(argv, capture_output=True, text=True, timeout=30)
    check(r.returncode == 0, "'%s' exits 0" % " ".join(os.path.basename(a) for a in argv),
          "exit %d, stderr %s" % (r.returncode, r.stderr.strip()))
    return r.stdout


def plain(roff):
    """A roff line without font escapes, quotes and hyphen escapes."""
    s = re.sub(r"\\f[BIRP]", "", roff)
    return s.replace("\\-", "-").replace('"', " ")


def parse_page(path):
    """{section: {subsection or '': [item tag lines]}}; items follow .TP."""
    sections, sec, sub = {}, None, ""
    lines = open(path).read().splitlines()
    for i, line in enumerate(lines):
        if line.startswith(".SH "):
            sec, sub = plain(line[4:]).strip(), ""
            sections.setdefault(sec, {"": []})
        elif line.startswith(".SS ") and sec:
            sub = plain(line[4:]).strip()
            sections[sec].setdefault(sub, [])
        elif line == ".TP" and sec and i + 1 < len(lines):
            tag = re.sub(r"^\.(B|I|BI|BR|IR|RB)\s+", "", lines[i + 1])
            sections[sec][sub].append(plain(tag).strip())
    return sections


def tag_flags(tags):
    return {f for t in tags for f in FLAG.findall(t)}


def exit_codes(help_text):
    """The statuses of an 'exit:' block: '0 ok, 1 failure, ...'."""
    m = re.search(r"^exit:(.*?)(?=^\S|\Z)", help_text, re.S | re.M)
    return set(re.findall(r"(?:^|,)\s*(\d+)\s", m.group(1).strip() + " ")) if m else set()


def check_page_basics(path, version):
    r = subprocess.run(["groff", "-man", "-ww", "-z", path], capture_output=True, text=True)
    check(r.returncode == 0 and not r.stderr.strip(), "%s formats without warnings" %
          os.path.basename(path), r.stderr.strip())
    r = subprocess.run(["man", "-l", path], capture_output=True, text=True,
                       env=dict(os.environ, MANWIDTH="80"))
    check(r.returncode == 0 and "NAME" in r.stdout and "SYNOPSIS" in r.stdout,
          "man -l %s renders" % os.path.basename(path), r.stderr.strip())
    th = next(l for l in open(path) if l.startswith(".TH "))
    check('"metrofarm %s"' % version in th, "%s is for version %s" %
          (os.path.basename(path), version), th.strip())


def farm_blocks(usage):
    """metrofarm's farm usage: {command: flags} and the 'common:' flags."""
    blocks, cur = {}, None
    for line in usage.splitlines():
        m = re.match(r"^  (\w+)\b(.*)", line)
        if m:
            cur = m.group(1)
            blocks[cur] = set(FLAG.findall(m.group(2)))
        elif line.startswith("common:"):
            cur = "common"
            blocks[cur] = set(FLAG.findall(line))
        elif line.startswith("exit:") or line.startswith("usage:"):
            cur = None
        elif cur and line.startswith("   "):
            blocks[cur] |= set(FLAG.findall(line))
    return blocks


def completion(src, words):
    script = 'source "$1"; shift; COMP_WORDS=("$@"); COMP_CWORD=$(($# - 1)); _metrofarm; ' \
             'printf "%s\\n" "${COMPREPLY[@]}"'
    r = subprocess.run(["bash", "-c", script, "bash",
                        os.path.join(src, "deploy", "bash-completion", "metrofarm")] + words,
                       capture_output=True, text=True, timeout=30)
    return set(r.stdout.split())


def check_cli(src, cli):
    page = parse_page(os.path.join(src, "docs", "man", "metrofarm.1"))
    main_help = run([cli, "--help"])
    render_help = run([cli, "render", "--help"])
    farm_help = run([cli, "submit", "--help"])
    compare_help = run([cli, "compare", "--help"])
    blocks = farm_blocks(farm_help)

    commands = {"render", "compare"} | (set(blocks) - {"common"})
    listed = set()
    for line in main_help.splitlines():
        m = re.match(r"^(?:usage:)?\s+metrofarm ([\w|]+)", line)
        if m:
            listed |= set(m.group(1).split("|"))
    same("metrofarm: the commands --help lists are the page's", commands, listed)
    same("metrofarm(1): one COMMANDS subsection per command", commands,
         set(page["COMMANDS"]) - {""})

    globals_ = set(blocks["common"])
    for line in main_help.splitlines():
        m = re.match(r"^\s+metrofarm (--[\w-]+)$", line)
        if m:
            globals_.add(m.group(1))
        elif "metrofarm" not in line:
            globals_ |= set(FLAG.findall(line))
    same("metrofarm(1) OPTIONS: the global flags", globals_, tag_flags(page["OPTIONS"][""]))

    per_command = {"render": set(FLAG.findall(render_help)),
                   "compare": set(FLAG.findall(compare_help))}
    per_command.update({c: f for c, f in blocks.items() if c != "common"})
    for c, flags in sorted(per_command.items()):
        same("metrofarm(1) COMMANDS %s: the flags" % c, flags,
             tag_flags(page["COMMANDS"].get(c, [])))

    helps = main_help + render_help + farm_help + compare_help
    same("metrofarm(1) ENVIRONMENT: the METROFARM_ variables", ENV.findall(helps),
         [t for t in tag_flags_env(page["ENVIRONMENT"][""]) if t.startswith("METROFARM_")])
    same("metrofarm(1) EXIT STATUS", exit_codes(farm_help),
         {t.split()[0] for t in page["EXIT STATUS"][""]})

    # Completion: each command's flags, no flag it does not take.
    same("completion: the commands", commands, completion(src, ["metrofarm", ""]))
    offered = completion(src, ["metrofarm", "-"])
    check(offered <= globals_ and (globals_ - {"-h"}) <= offered,
          "completion: the global flags", "offered %s" % sorted(offered))
    common = blocks["common"]
    for c, flags in sorted(per_command.items()):
        offered = completion(src, ["metrofarm", c, "-"])
        allowed = flags | (common if c not in ("render", "compare") else set())
        check((flags - {"-h"}) <= offered and offered <= allowed,
              "completion: metrofarm %s -<TAB> offers its flags" % c,
              "missing %s, extra %s" % (sorted(flags - {"-h"} - offered),
                                        sorted(offered - allowed)))


def tag_flags_env(tags):
    return {w for t in tags for w in re.findall(r"[A-Z_]{3,}", t)}


def check_daemon(src, binary, page_name):
    page = parse_page(os.path.join(src, "docs", "man", page_name))
    text = run([binary, "--help"])
    name = os.path.basename(binary)
    same("%s OPTIONS: the flags" % page_name, FLAG.findall(text),
         tag_flags(page["OPTIONS"][""]))
    env_page = [t for t in tag_flags_env(page.get("ENVIRONMENT", {"": []})[""])
                if t.startswith("METROFARM_")]
    same("%s ENVIRONMENT: the METROFARM_ variables" % page_name, ENV.findall(text), env_page)
    same("%s EXIT STATUS" % page_name, exit_codes(text),
         {t.split()[0] for t in page["EXIT STATUS"][""]})
    check("FILES" in page, "%s has a FILES section" % page_name)
    check(text.startswith("usage: %s" % name), "%s --help starts with its usage" % name)


def main():
    src, cli, coord, worker = sys.argv[1:5]
    version = run([cli, "--version"]).split()[1]
    for b in (coord, worker):
        check(run([b, "--version"]).split()[1] == version, "%s has version %s" %
              (os.path.basename(b), version))
    for page in ("metrofarm.1", "metrofarm-coordinator.8", "metrofarm-worker.8"):
        check_page_basics(os.path.join(src, "docs", "man", page), version)
    r = subprocess.run(["bash", "-n", os.path.join(src, "deploy", "bash-completion",
                                                   "metrofarm")])
    check(r.returncode == 0, "the bash completion parses")
    check_cli(src, cli)
    check_daemon(src, coord, "metrofarm-coordinator.8")
    check_daemon(src, worker, "metrofarm-worker.8")
    if failures:
        print("%d check(s) failed" % len(failures))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

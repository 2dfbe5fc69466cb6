#!/usr/bin/env python3
"""Compares the device code of a CUDA source at two revisions, kernel by kernel, without a GPU.

    tools/ptx_compare.py [--base REV] [--new REV|WORKTREE] [--file kernels/raycast.cu]
                         [--build-dir build] [--arch sm_90] [--show-new]

Each side is compiled to PTX with nvcc (the flags of the library's CUDA build), then assembled by
ptxas -v for its resources. Every kernel (.entry) of the base is reported as unchanged (the same
normalised PTX), changed or gone, with its registers, stack and spills at both revisions.
The normalisation only removes what differs between builds of the same code: the anonymous
namespace's name (it carries the file name and a hash), basic-block labels, local-depot numbers
and parameter names. A kernel renamed (a template argument added) is matched by its code. Directives such as .maxntid and .minnctapersm are kept. ptxas allocates
registers from them, so a kernel whose body is the same can still compile differently (session 17:
a default `__launch_bounds__(128, 1)` took a kernel from 128 to 148 registers).

--base defaults to HEAD, --new to the working tree. A revision is exported whole (git archive),
so its headers are its own. Exit status: 0 if every base kernel is unchanged, 1 if any changed or
is gone, 2 on a tool or compile error.
"""
import argparse
import difflib
import os
import re
import shutil
import subprocess
import sys
import tempfile

NVCC_FLAGS = ["-O3", "-DNDEBUG", "--expt-relaxed-constexpr", "-std=c++17", "-x", "cu"]


def run(cmd, **kw):
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)
    if p.returncode != 0:
        sys.stderr.write(f"ptx_compare: {' '.join(cmd[:3])} ... failed (rc {p.returncode}):\n{p.stderr[-4000:]}\n")
        sys.exit(2)
    return p


def tool(name):
    for d in (os.environ.get("CUDA_HOME", ""), "/usr/local/cuda"):
        path = os.path.join(d, "bin", name) if d else ""
        if path and os.access(path, os.X_OK):
            return path
    path = shutil.which(name)
    if not path:
        sys.stderr.write(f"ptx_compare: {name} not found (set CUDA_HOME or put it on PATH)\n")
        sys.exit(2)
    return path


def source_tree(repo, rev, tmp):
    """The source root of rev: the working tree itself, or an export of the revision."""
    if rev in (None, "", "WORKTREE"):
        return repo
    out = os.path.join(tmp, re.sub(r"[^A-Za-z0-9_.-]", "_", rev))
    os.makedirs(out)
    archive = subprocess.run(["git", "-C", repo, "archive", rev], stdout=subprocess.PIPE)
    if archive.returncode != 0:
        sys.stderr.write(f"ptx_compare: git archive {rev} failed\n")
        sys.exit(2)
    subprocess.run(["tar", "-x", "-C", out], input=archive.stdout, check=True)
    return out


def compile_side(root, args, tmp, tag):
    src = os.path.join(root, args.file)
    if not os.path.exists(src):
        sys.stderr.write(f"ptx_compare: {src}: no such file\n")
        sys.exit(2)
    ptx = os.path.join(tmp, tag + ".ptx")
    inc = [os.path.join(root, "include"), os.path.join(args.repo, args.build_dir, "generated", "include"),
           os.path.join(root, "host"), os.path.join(root, "kernels"), "/usr/include/eigen3"]
    run([tool("nvcc"), "-ptx", *[f"-I{d}" for d in inc], *NVCC_FLAGS, f"-arch={args.arch}", src, "-o", ptx])
    info = run([tool("ptxas"), "-v", f"-arch={args.arch}", ptx, "-o", os.devnull]).stderr
    return open(ptx).read(), resources(info)


ANON = re.compile(r"\d*_GLOBAL__N__[0-9a-f]+_[0-9]+_[A-Za-z0-9_]+?_cu_[0-9a-f]+_[0-9]+")


def kernels(ptx):
    """Kernel name -> normalised body."""
    ptx = ANON.sub("ANON", ptx)
    out = {}
    for m in re.finditer(r"\.entry (\S+)\((.*?)\n}\n", ptx, re.S):
        body = m.group(2)
        body = re.sub(r"\S*_param_(\d+)", r"P\1", body)
        body = re.sub(r"\$L__BB\d+_", "BB_", body)
        body = re.sub(r"__local_depot\d+", "DEPOT", body)
        out[m.group(1)] = body
    return out


def strip_directives(body):
    """The code of a kernel without its performance directives (.maxntid, .minnctapersm, ...)."""
    return re.sub(r"^\s*\.(maxntid|reqntid|minnctapersm|maxnreg|maxclusterrank|reqnctapercluster)\b[^\n]*\n", "",
                  body, flags=re.M)


def resources(ptxas_log):
    """Mangled kernel name (anonymous namespace normalised) -> 'R regs, S B stack, spills s/l'."""
    res, name = {}, None
    for line in ptxas_log.splitlines():
        m = re.search(r"Compiling entry function '([^']+)'", line)
        if m:
            name = ANON.sub("ANON", m.group(1))
            res[name] = {}
            continue
        if name is None:
            continue
        m = re.search(r"(\d+) bytes stack frame, (\d+) bytes spill stores, (\d+) bytes spill loads", line)
        if m:
            res[name]["stack"], res[name]["st"], res[name]["ld"] = m.groups()
        m = re.search(r"Used (\d+) registers", line)
        if m:
            res[name]["regs"] = m.group(1)
    return res


def fmt(r):
    if not r:
        return "?"
    return f"{r.get('regs', '?')} regs, {r.get('stack', '?')} B stack, spills {r.get('st', '?')}/{r.get('ld', '?')} B"


def short(name):
    s = name.split("ANON", 1)[-1]
    return s[:90]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", default="HEAD")
    ap.add_argument("--new", default="WORKTREE")
    ap.add_argument("--file", default="kernels/raycast.cu")
    ap.add_argument("--build-dir", default="build", help="its generated/include is used (configure it first)")
    ap.add_argument("--arch", default="sm_90")
    ap.add_argument("--show-new", action="store_true", help="also list kernels only the new side has")
    args = ap.parse_args()
    args.repo = subprocess.run(["git", "rev-parse", "--show-toplevel"], stdout=subprocess.PIPE, text=True,
                               cwd=os.path.dirname(os.path.abspath(__file__))).stdout.strip()
    gen = os.path.join(args.repo, args.build_dir, "generated", "include")
    if not os.path.isdir(gen):
        sys.stderr.write(f"ptx_compare: {gen} not found: configure {args.build_dir} first (cmake -B {args.build_dir})\n")
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        base_ptx, base_res = compile_side(source_tree(args.repo, args.base, tmp), args, tmp, "base")
        new_ptx, new_res = compile_side(source_tree(args.repo, args.new, tmp), args, tmp, "new")
    a, b = kernels(base_ptx), kernels(new_ptx)
    # a kernel renamed (e.g. a template argument added) is matched by its code without directives
    by_code = {}
    for k in set(b) - set(a):
        by_code.setdefault(strip_directives(b[k]), []).append(k)
    same = changed = gone = 0
    matched = set()
    for k, body in a.items():
        notes = []
        if k in b:
            status = "unchanged" if b[k] == body else "CHANGED"
            if base_res.get(k) != new_res.get(k):
                notes.append(f"-> {fmt(new_res.get(k))}")
        else:
            # renamed (e.g. a template argument added): the new kernels with the same code; with
            # other directives ptxas may allocate differently, so each is listed with its resources
            cands = by_code.get(strip_directives(body), [])
            exact = [c for c in cands if b[c] == body]
            matched.update(cands)
            if exact:
                status = "renamed"
                notes.append(f"(now {short(exact[0])}: {fmt(new_res.get(exact[0]))})")
            elif cands:
                status = "CHANGED"
                notes.append("[the same code with other directives in: " +
                             "; ".join(f"{short(c)}: {fmt(new_res.get(c))}" for c in sorted(cands)) + "]")
            else:
                status = "GONE"
        same += status in ("unchanged", "renamed")
        changed += status == "CHANGED"
        gone += status == "GONE"
        print(" ".join([f"{status:9s} {short(k)}: {fmt(base_res.get(k))}"] + notes))
    extra = sorted(set(b) - set(a) - matched)
    if args.show_new:
        for k in extra:
            print(f"{'NEW':9s} {short(k)}: {fmt(new_res.get(k))}")
    print(f"ptx_compare: {len(a)} base kernels ({args.base}) against {args.new}: {same} unchanged, "
          f"{changed} changed, {gone} gone; {len(extra)} new")
    return 0 if changed == 0 and gone == 0 else 1


if __name__ == "__main__":
    sys.exit(main())

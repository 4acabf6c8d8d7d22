"""The compiled kernels' cache key: a kernel's cache entry is valid only while every source it can link is unchanged.

numba keys a cached kernel on the content of *its own* source file (a SHA-256 of the file, numba >= 0.61)
but links the machine code of every kernel it calls, from any file, and freezes the module-level
constants it reads, into that entry. After an edit of a callee's file the caller's entry still loads
and runs the old callee: a stale cache, silently wrong results.

flexsat replaces numba's source stamp for its own files by the hash of the file's *module import
closure*: the file itself and, transitively, every flexsat module it imports at module level (the
only way a kernel can reach another kernel or a global constant: numba resolves the globals of the
kernel's own module, which name what the module imported). Editing any file in that closure changes
the stamp, numba finds the index stale and recompiles the caller; editing a file outside it (a
report, the CLI) invalidates nothing. The stamp is computed once per file and process (an AST scan
of the closure's top-level imports and one SHA-256 per file: a few milliseconds for the package).

How: :func:`install` puts three locators in front of numba's list (``numba.core.caching.CacheImpl``,
the same classes numba uses for ``$NUMBA_CACHE_DIR``, ``__pycache__`` beside the source and the
user-wide cache, in that order of preference) that differ from numba's only in
:meth:`get_source_stamp`, and only for files inside the flexsat package; every other file keeps
numba's own locators. :mod:`flexsat` calls :func:`install_when_numba_loads` when it is imported: the locators go in
place right after numba's own import, before any kernel is decorated (the locator is chosen when
``@njit(cache=True)`` builds the dispatcher), and ``import flexsat`` itself does not import numba. Where a numba
release lacks these internals, :func:`install` logs it and leaves numba's own per-file stamp
(the cache then behaves as plain numba; ``tests/test_jit_cache.py`` fails, so it cannot go
unnoticed).

:func:`install` also puts in place what makes a cold compilation short and safe in several processes: large kernels
compiled once and called by reference (:func:`by_reference`), a lock on each index update and on each kernel being
compiled (:func:`_install_index_lock`, :func:`_install_compile_lock`), and each outermost compilation run on one
large Python frame (:func:`_install_deep_frame`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import re
import logging
import threading
import types
from functools import lru_cache
from pathlib import Path

__all__ = ["PACKAGE_DIR", "ERROR_MODEL", "KERNEL", "HELPER", "BORROW", "BORROW_HELPER", "by_reference", "import_closure",
           "closure_stamp", "install", "install_when_numba_loads", "installed"]

# ------------------------------------------------------------------------------------------------
# the JIT policy: every flexsat kernel is decorated with one of these presets (``@njit(**KERNEL)``)
# ------------------------------------------------------------------------------------------------

#: The one error model of flexsat's kernels: numpy's (a float division by zero gives inf or NaN, as numpy's own
#: arithmetic, without a check per division; a kernel that must not divide by zero tests it itself, and the loop's
#: finiteness checks catch what follows). Results of every division by a non-zero number are the same in both models.
ERROR_MODEL = "numpy"
#: A kernel: called from Python or from other kernels, cached on disk (with the import-closure stamp below).
KERNEL = dict(cache=True, no_cfunc_wrapper=True, error_model=ERROR_MODEL)
#: A helper called from kernels only: no CPython wrapper (a tenth of the QP's compile time).
HELPER = dict(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True, error_model=ERROR_MODEL)
#: A hot kernel that allocates nothing and keeps no reference (the plant's RK4 path): compiled without numba's
#: reference counting (its private ``_nrt=False`` option, which numba uses for its own hot helpers); every array it
#: touches is borrowed from the caller for the call, and numba refuses to compile an allocation in it.
BORROW = dict(KERNEL, _nrt=False)
#: A helper that borrows its arrays (as :data:`BORROW`) and is called from kernels only (as :data:`HELPER`): the steps
#: of the MPC's fallback chain, which read a handle's payload once per MPC step (no reference counts to keep).
BORROW_HELPER = dict(HELPER, _nrt=False)

log = logging.getLogger(__name__)


# ------------------------------------------------------------------------------------------------
# compiled units: a large kernel's callers call its machine code instead of re-optimising a copy of it
# ------------------------------------------------------------------------------------------------


def by_reference(dispatcher):
    """Make a large kernel a compiled unit of its own: its callers call its machine code, they do not copy it.

    numba links the optimised LLVM module of every kernel a kernel calls into the caller's module and optimises and
    emits the whole again, at every level of the call tree: the QP's code was optimised and emitted six times on
    the way up to the compiled periods (issue 22's measurement, ``benchmarks.compile_profile``). A kernel decorated
    ``@by_reference`` above its ``@njit(**KERNEL)`` is compiled once; a caller's module only *declares* its entry
    symbol, and the JIT engine resolves the call to the one copy already loaded. The arithmetic is the same code,
    so results are bit-identical; only the inlining of that one call is lost, which is why this is for large
    kernels called a few times per step (the QP, the MPC step, the loop step), not for small helpers.

    A caller's disk-cache entry then has an unresolved symbol; the entry records the callee (:class:`_Callee`)
    among numba's ``reload_init`` actions, which numba runs before it loads the entry, so the callee is loaded (or
    compiled) first and its symbol known. Where numba lacks the internals, this is a no-op (plain linking).
    """
    original = getattr(dispatcher, "add_overload", None)
    if original is None:  # NUMBA_DISABLE_JIT: the plain Python function
        return dispatcher

    def add_overload(cres):
        _mark(dispatcher, cres)
        original(cres)

    dispatcher.add_overload = add_overload
    for cres in list(dispatcher.overloads.values()):  # kernels compiled at decoration (an explicit signature)
        _mark(dispatcher, cres)
    return dispatcher


def _mark(dispatcher, cres) -> None:
    py = dispatcher.py_func
    cres.library._flexsat_callee = _Callee(py.__module__, py.__qualname__, tuple(cres.signature.args),
                                           cres.fndesc.mangled_name)


@dataclasses.dataclass(frozen=True)
class _Callee:
    """A by-reference callee as a caller's cache entry records it: module, name, argument types, entry symbol.

    Called (numba's ``reload_init``) before the caller's machine code is loaded: loads or compiles the callee for
    those types and, where this process gave its entry another symbol (numba's names carry a per-process id),
    binds the recorded symbol to the loaded entry's address.
    """

    module: str
    qualname: str
    args: tuple
    symbol: str

    def __call__(self) -> None:
        import llvmlite.binding as llvm

        dispatcher = getattr(importlib.import_module(self.module), self.qualname)
        cres = dispatcher.overloads.get(self.args)
        if cres is None:
            dispatcher.compile(self.args)
            cres = dispatcher.overloads[self.args]
        if cres.fndesc.mangled_name != self.symbol:
            llvm.add_symbol(self.symbol, cres.library.get_pointer_to_function(cres.fndesc.mangled_name))


def _install_index_lock() -> bool:
    """Serialise numba's cache-index updates between processes (an exclusive ``flock`` per index file).

    numba saves a new cache entry by reading the index, adding the entry under the next free data-file number
    and writing the index back. Two processes compiling different signatures of one kernel at the same moment
    (the two halves of :func:`flexsat.kernels.compile_ahead`, campaign workers on a cold cache) could both take
    number 1, and the index of one would then name the other's machine code. The lock makes the
    read-modify-write atomic. Where ``fcntl`` is missing (Windows) nothing changes, and flexsat compiles in one
    process only there.
    """
    try:
        import fcntl
        from numba.core.caching import IndexDataCacheFile
    except ImportError:
        return False
    save = IndexDataCacheFile.save
    if getattr(save, "_flexsat", False):
        return True

    def locked_save(self, key, data):
        try:
            lock = open(self._index_path + ".lock", "a")  # noqa: SIM115 - closed below
        except OSError:  # a read-only cache folder: numba's own save reports it
            return save(self, key, data)
        with lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                return save(self, key, data)
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)

    locked_save._flexsat = True
    IndexDataCacheFile.save = locked_save
    return True


#: Longest wait for another process compiling the same kernel, s (then this one compiles it too).
COMPILE_WAIT_S = 300.0
_HELD: dict = {}  # id(FunctionCache) -> (pid, open lock file) while this process compiles that kernel (a signature)


def _install_compile_lock() -> bool:
    """Processes on one cache compile each flexsat kernel once: one compiles, the others wait and load it.

    On a cache miss of a flexsat kernel, the process takes an exclusive ``flock`` on ``<index>.<signature
    hash>.compiling`` before compiling, and lets it go once the entry is saved (or the compilation failed). A process that finds the
    lock taken waits for it (at most :data:`COMPILE_WAIT_S`), then loads what the other saved. The two halves of
    :func:`flexsat.kernels.compile_ahead` and campaign workers on a cold cache so share the work instead of
    repeating it. A process that dies lets its locks go with it. The call graph of the kernels has no cycle, so
    no two processes can wait for each other. Where ``fcntl`` is missing, nothing changes.
    """
    try:
        import fcntl
        from numba.core import caching, event
    except ImportError:
        return False
    load, save = caching.Cache.load_overload, caching.Cache.save_overload
    if getattr(load, "_flexsat", False):
        return True
    import os
    import time

    def release(cache) -> None:
        held = _HELD.pop(id(cache), None)
        if held is not None and held[0] == os.getpid():
            try:
                fcntl.flock(held[1], fcntl.LOCK_UN)
            finally:
                held[1].close()

    def load_overload(self, sig, target_context):
        cres = load(self, sig, target_context)
        locator = getattr(getattr(self, "_impl", None), "locator", None)
        if cres is not None or id(self) in _HELD or not type(locator).__name__.startswith("FlexsatClosure"):
            return cres
        try:
            locator.ensure_cache_path()
            tag = hashlib.sha1(str(sig).encode("utf-8")).hexdigest()[:16]  # one lock per signature
            lock = open(f"{self._cache_file._index_path}.{tag}.compiling", "a")  # noqa: SIM115 - held while compiling
        except (OSError, AttributeError):
            return None
        t_end = time.monotonic() + COMPILE_WAIT_S
        while True:
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError:  # another process compiles this kernel
                if time.monotonic() > t_end:
                    log.warning("waited %.0f s for another process compiling %s; compiling it here",
                                COMPILE_WAIT_S, self._name)
                    lock.close()
                    return None
                time.sleep(0.05)
        cres = load(self, sig, target_context)  # what the other process saved meanwhile
        if cres is not None:
            fcntl.flock(lock, fcntl.LOCK_UN)
            lock.close()
            return cres
        _HELD[id(self)] = (os.getpid(), lock)
        return None

    def save_overload(self, sig, data):
        try:
            return save(self, sig, data)
        finally:
            release(self)

    class _Failed(event.Listener):
        """Lets the lock go when a compilation raised (no entry is saved then)."""

        def on_start(self, ev):
            pass

        def on_end(self, ev):
            if getattr(ev, "_exc_details", None) is not None:
                cache = getattr(ev.data.get("dispatcher"), "_cache", None)
                if cache is not None:
                    release(cache)

    load_overload._flexsat = True
    caching.Cache.load_overload = load_overload
    caching.Cache.save_overload = save_overload
    event.register("numba:compile", _Failed())
    return True


#: Slots of the frame that a compilation runs on (:func:`_install_deep_frame`): 2.4 MB, so CPython gives it a 4 MB
#: chunk of its frame stack and numba's whole recursion fits in the 1.6 MB above it.
DEEP_FRAME_SLOTS = 300_000
_DEPTH = threading.local()


def _install_deep_frame() -> bool:
    """Run each outermost numba compilation on one large Python frame, so that its recursion never frees and maps
    again a chunk of the interpreter's frame stack.

    CPython >= 3.11 keeps Python frames in 16 KB chunks that it maps (``mmap``) when a call needs room and
    unmaps as soon as the call that needed it returns. numba's compiler recurses deeply and back, again and again
    across one such chunk boundary: on a cold compile of S2's plant, 270 000 page faults and about 2 s of system
    time (about 15 % of its compilation; ``strace -c`` shows the ``mmap``/``munmap`` pairs). A frame much larger than
    a chunk gets a chunk of its own sized to the next power of two, with the room above it for every frame the
    compilation pushes; pages of it that the compilation never reaches are never touched. Nothing but where the
    interpreter keeps its frames changes: the compiled code is the same.
    """
    try:
        from numba.core.dispatcher import Dispatcher
    except ImportError as exc:  # pragma: no cover - numba internals changed
        log.debug("numba's dispatcher not found (%s); compilations on ordinary frames", exc)
        return False
    compile_ = Dispatcher.compile
    if getattr(compile_, "_flexsat", False):
        return True

    def call(fn, a, b):
        return fn(a, b)

    try:
        code = call.__code__
        deep = types.FunctionType(code.replace(co_stacksize=code.co_stacksize + DEEP_FRAME_SLOTS, co_name="deep_call"),
                                  {}, "deep_call")
    except (AttributeError, TypeError, ValueError) as exc:  # pragma: no cover - an interpreter without code.replace
        log.debug("no large frame for compilations (%s)", exc)
        return False

    def compile_on_deep_frame(self, sig):
        if getattr(_DEPTH, "inside", False):
            return compile_(self, sig)
        _DEPTH.inside = True
        try:
            return deep(compile_, self, sig)
        finally:
            _DEPTH.inside = False

    compile_on_deep_frame._flexsat = True
    compile_on_deep_frame.__wrapped__ = compile_
    Dispatcher.compile = compile_on_deep_frame
    return True


def _install_by_reference() -> bool:
    """Make numba's code libraries declare, not link, the by-reference callees (:func:`by_reference`)."""
    try:
        from numba.core.codegen import CPUCodeLibrary
    except ImportError as exc:  # pragma: no cover - numba internals changed
        log.warning("numba's code library not found (%s); kernels link their callees' code", exc)
        return False
    link = CPUCodeLibrary.add_linking_library
    if getattr(link, "_flexsat", False):
        return True

    def add_linking_library(self, library):
        callee = getattr(library, "_flexsat_callee", None)
        if callee is None:
            return link(self, library)
        library._ensure_finalized()  # its machine code is in the JIT engine before the caller's is
        self._reload_init.add(callee)

    add_linking_library._flexsat = True
    CPUCodeLibrary.add_linking_library = add_linking_library
    _install_reload_init_of_loaded()
    return True


def _install_reload_init_of_loaded() -> None:
    """A kernel loaded from the cache keeps its ``reload_init`` on its code library, as a compiled one does.

    numba runs a cached entry's ``reload_init`` when it loads it but leaves the loaded library's own set empty; a
    kernel compiled later in that process that links it (a plain callee, such as the baseline's outer step, which
    calls the QP by reference) then inherits nothing, and its own cache entry would miss the by-reference callees
    of that callee (:class:`_Callee`): a later process loading it before anything loaded those callees would call
    an unresolved symbol. Here the loaded library gets the entry's set back."""
    try:
        from numba.core.compiler import CompileResult

        rebuild = CompileResult.__dict__["_rebuild"].__func__
    except (ImportError, KeyError, AttributeError) as exc:  # pragma: no cover - numba internals changed
        log.warning("numba's CompileResult._rebuild not found (%s); a kernel compiled over a cached callee may miss "
                    "its by-reference callees", exc)
        return
    if getattr(rebuild, "_flexsat", False):
        return

    def _rebuild(cls, target_context, libdata, fndesc, env, signature, objectmode, lifted, typeann, reload_init,
                 referenced_envs):
        cres = rebuild(cls, target_context, libdata, fndesc, env, signature, objectmode, lifted, typeann,
                       reload_init, referenced_envs)
        if reload_init:
            cres.library._reload_init.update(reload_init)
        return cres

    _rebuild._flexsat = True
    CompileResult._rebuild = classmethod(_rebuild)

#: The flexsat package directory whose files get closure stamps.
PACKAGE_DIR = Path(__file__).resolve().parent

_STATE = {"installed": False}


def _module_file(dotted: str) -> Path | None:
    """The source file of flexsat module ``dotted`` (``"flexsat.control.lmpc"``), or None."""
    parts = dotted.split(".")
    if not parts or parts[0] != "flexsat":
        return None
    base = PACKAGE_DIR.joinpath(*parts[1:])
    if base.with_suffix(".py").is_file():
        return base.with_suffix(".py")
    if (base / "__init__.py").is_file():
        return base / "__init__.py"
    return None


def _package_of(path: Path) -> str:
    """Dotted package that contains ``path`` (for relative imports)."""
    rel = path.relative_to(PACKAGE_DIR).with_suffix("")
    parts = ["flexsat", *rel.parts]
    if parts[-1] == "__init__":
        return ".".join(parts[:-1])
    return ".".join(parts[:-1])


_FROM = re.compile(r"^from[ \t]+(\.*[\w.]*)[ \t]+import[ \t]+(\([^)]*\)|[^\n#]*)", re.M)
_IMPORT = re.compile(r"^import[ \t]+([^\n#]*)", re.M)


@lru_cache(maxsize=None)
def _top_level_imports(path: Path) -> frozenset[Path]:
    """flexsat files imported by ``path`` at module level (import statements at column 0).

    ``import flexsat.a.b`` and ``from flexsat.a import b`` with ``b`` a submodule name ``a/b.py``;
    ``from flexsat.a import name`` with ``name`` not a submodule names the package's ``a/__init__.py``
    (where ``name`` is defined or re-exported; its own imports follow in :func:`import_closure`).
    Imports inside functions and classes (indented) are left out: they run after the module's
    kernels were decorated and no kernel can reach what they bind. flexsat's modules import at
    column 0 only (``tests/test_jit_cache.py`` checks that no flexsat import hides in a top-level
    ``if``/``try``). A regular-expression scan: 30 times faster than parsing the module.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return frozenset()
    found: set[Path] = set()
    for m in _FROM.finditer(text):
        mod, names = m.group(1), m.group(2)
        if mod.startswith("."):
            level = len(mod) - len(mod.lstrip("."))
            pkg = _package_of(path).split(".")
            pkg = pkg[: len(pkg) - (level - 1)] if level > 1 else pkg
            mod = ".".join(pkg + ([mod.lstrip(".")] if mod.lstrip(".") else []))
        if mod != "flexsat" and not mod.startswith("flexsat."):
            continue
        for name in names.strip("()").replace("\n", " ").split(","):
            name = name.split("#")[0].strip().split(" as ")[0].strip()
            if not name:
                continue
            f = _module_file(f"{mod}.{name}") or _module_file(mod)
            if f is not None:
                found.add(f)
    for m in _IMPORT.finditer(text):
        for name in m.group(1).split(","):
            name = name.strip().split(" as ")[0].strip()
            f = _module_file(name) if name.startswith("flexsat") else None
            if f is not None:
                found.add(f)
    found.discard(path)
    return frozenset(found)


@lru_cache(maxsize=None)
def import_closure(path: Path) -> tuple[Path, ...]:
    """``path`` and every flexsat file it reaches through module-level imports, sorted."""
    path = Path(path).resolve()
    seen = {path}
    todo = [path]
    while todo:
        for dep in _top_level_imports(todo.pop()):
            if dep not in seen:
                seen.add(dep)
                todo.append(dep)
    return tuple(sorted(seen))


@lru_cache(maxsize=None)
def _file_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@lru_cache(maxsize=None)
def closure_stamp(path: Path) -> str:
    """SHA-256 over (relative path, content SHA-256) of every file of :func:`import_closure`."""
    h = hashlib.sha256(b"flexsat-closure-v1\0")
    for f in import_closure(Path(path).resolve()):
        h.update(str(f.relative_to(PACKAGE_DIR)).encode())
        h.update(b"\0")
        h.update(_file_digest(f).encode())
        h.update(b"\0")
    return h.hexdigest()


def _in_package(py_file) -> bool:
    try:
        Path(py_file).resolve().relative_to(PACKAGE_DIR)
    except (ValueError, OSError):
        return False
    return str(py_file).endswith(".py")


def install() -> bool:
    """Put the closure-stamp locators in front of numba's (idempotent). Returns whether they are in place."""
    if _STATE["installed"]:
        return True
    try:
        from numba.core import caching
    except Exception as exc:  # pragma: no cover - numba missing or broken: nothing is cached anyway
        log.debug("numba caching unavailable (%s)", exc)
        return False
    try:
        impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl  # public from numba 0.61
        bases = (caching.UserProvidedCacheLocator, caching.InTreeCacheLocator, caching.UserWideCacheLocator)
    except AttributeError as exc:  # pragma: no cover - numba internals changed
        log.warning("numba's cache locators not found (%s); kernel cache keyed on each file only", exc)
        return False

    ours = []
    for base in bases:
        def from_function(cls, py_func, py_file, _base=base):
            if not _in_package(py_file):
                return None
            return super(cls, cls).from_function(py_func, py_file)

        def get_source_stamp(self):
            return closure_stamp(Path(self._py_file).resolve())

        ours.append(type(f"FlexsatClosure{base.__name__}", (base,),
                         {"from_function": classmethod(from_function), "get_source_stamp": get_source_stamp,
                          "__doc__": f"numba's {base.__name__} with the import-closure source stamp "
                                     f"(:mod:`flexsat.jit`)."}))
    impl._locator_classes = [*ours, *[c for c in impl._locator_classes if not c.__name__.startswith("FlexsatClosure")]]
    _install_by_reference()
    _install_index_lock()
    _install_compile_lock()
    _install_deep_frame()
    _STATE["installed"] = True
    return True


def installed() -> bool:
    """Whether :func:`install` has put the closure-stamp locators in place in this process."""
    return _STATE["installed"]


class _AfterNumbaImport:
    """A ``sys.meta_path`` finder that runs :func:`install` right after ``numba`` is first imported.

    ``import flexsat`` must not import numba (configuration and CLI errors stay fast), yet the
    locators must be in place before the first flexsat kernel is decorated, which needs numba
    imported first. This finder wraps the loader of the top-level ``numba`` package once, calls
    :func:`install` when its module has executed, and removes itself.
    """

    def find_spec(self, name, path=None, target=None):
        if name != "numba":
            return None
        import importlib.util
        import sys

        sys.meta_path.remove(self)
        spec = importlib.util.find_spec("numba")
        if spec is None or spec.loader is None:
            return spec
        loader = spec.loader
        exec_module = loader.exec_module

        def exec_then_install(module):
            exec_module(module)
            install()

        loader.exec_module = exec_then_install
        return spec


def install_when_numba_loads() -> None:
    """:func:`install` now if numba is imported, otherwise just after its first import (:class:`_AfterNumbaImport`)."""
    import sys

    if "numba" in sys.modules:
        install()
    elif not any(isinstance(f, _AfterNumbaImport) for f in sys.meta_path):
        sys.meta_path.insert(0, _AfterNumbaImport())

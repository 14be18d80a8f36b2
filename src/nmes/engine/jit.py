"""numba compilation of the single-source laws.

Every law of the package (plant right-hand sides, controllers, sensors, the tick) is a
plain Python function of scalars and packed ``(rows, B)`` arrays. This module compiles
them: :func:`inline` for the pieces that the tick inlines, with the branch-free
transcendental functions of :mod:`nmes.engine.vmath` bound in place of numpy's (they let
LLVM vectorise loops over subjects), and :func:`compiled` for a law called on its own
(a controller's ``step`` in the real-time loop).

Rebinding a function's globals (``rebind``) is how one source gets several builds: the
tick source names ``plant_rhs``, ``ctrl_law`` and ``sense_law`` as globals, and each
combination of components is compiled with its own functions bound there.
"""

from __future__ import annotations

import contextlib
import hashlib
import inspect
import os
import types

import numpy as np

try:
    import numba as nb
except ValueError as _exc:  # numba refuses its environment at import (NUMBA_NUM_THREADS=0)
    from nmes.errors import NmesError

    raise NmesError(f"numba cannot start: {_exc} (see the NUMBA_* environment "
                    "variables)") from None
from numba import types as nt
from numba.core import config as _nb_config
from numba.core.caching import FunctionCache
from numba.core.registry import CPUDispatcher
from numba.extending import intrinsic

from nmes.engine import vmath

#: Environment variable: "256" keeps LLVM's own vector width on CPUs that prefer 256 bits.
VECTOR_BITS_ENV = "NMES_VECTOR_BITS"


def _prefer_full_vectors() -> str | None:
    """Let LLVM use 512-bit vectors on a CPU with AVX-512 (features ``-prefer-256-bit``).

    LLVM tunes Skylake-X, Ice Lake and later server CPUs to prefer 256-bit vectors; the
    batch tick's subject loops are arithmetic on contiguous rows and run faster at full
    width (measured on an Ice Lake Xeon, knee + RISE, 64 subjects on one core: 131 ->
    104-108 ns per subject-tick; docs/scale.md). The element-wise arithmetic is the same
    at any width (no reductions are reordered), so results do not depend on it
    (tests/engine/test_vector_width.py). This sets numba's target features for the
    process, and only if numba has not compiled anything yet and none of
    ``NUMBA_CPU_FEATURES``, ``NUMBA_CPU_NAME``, ``NUMBA_ENABLE_AVX=0`` and
    ``NMES_VECTOR_BITS=256`` is set; numba's disk cache keys on the features, so builds
    of either width never mix.
    Returns the features set, or None.
    """
    from numba.core.registry import cpu_target

    if (os.environ.get(VECTOR_BITS_ENV) == "256" or _nb_config.CPU_FEATURES is not None
            or _nb_config.CPU_NAME is not None
            or "_toplevel_target_context" in vars(cpu_target)):
        return None
    from numba.core import codegen

    try:  # numba's own view of the host (it honours NUMBA_ENABLE_AVX=0)
        codegen.initialize_llvm()
        feats = codegen.get_host_cpu_features()
    except Exception:  # an llvmlite that changed its API: keep numba's defaults
        return None
    if "+avx512f" not in feats.split(","):
        return None
    _nb_config.CPU_FEATURES = feats + ",-prefer-256-bit"
    return _nb_config.CPU_FEATURES


VECTOR_FEATURES = _prefer_full_vectors()


def _bitcast(src, dst):
    """An intrinsic reinterpreting a ``src`` value's bits as ``dst`` (same width)."""

    @intrinsic
    def cast(typingctx, x):
        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], context.get_value_type(dst))

        return dst(src), codegen

    return cast


_bits_to_float = _bitcast(nt.int64, nt.float64)
_float_to_bits = _bitcast(nt.float64, nt.int64)


@intrinsic
def _llvm_sqrt(typingctx, x):
    sig = nt.float64(nt.float64)

    def codegen(context, builder, signature, args):
        fn = builder.module.declare_intrinsic("llvm.sqrt", [args[0].type])
        return builder.call(fn, args)

    return sig, codegen


def lone_column(a: np.ndarray) -> np.ndarray:
    """The one column of a C-contiguous ``(rows, 1)`` array as a unit-stride 1-D view: a
    lone subject's rows, which a law's loops over them then vectorise. Compiled, it is the
    view itself; ``a.reshape(rows)`` costs numba a checked call into its C helper (NN
    backstepping's law, which took two per sample: 396 -> 368 ns per call, measured)."""
    if a.ndim != 2 or a.shape[1] != 1 or not a.flags.c_contiguous:
        raise ValueError(f"lone_column: a C-contiguous (rows, 1) array, not {a.shape}")
    return a.reshape(a.shape[0])


def flat_view(a: np.ndarray) -> np.ndarray:
    """A C-contiguous 2-D array's items as one unit-stride 1-D view (row after row): a
    batch law copies a subject's column into it to run the lone subject's loops (see
    :func:`nmes.controllers.nn_backstepping.nn_backstepping_law`). Compiled, like
    :func:`lone_column`, it is the view itself, with no call."""
    if a.ndim != 2 or not a.flags.c_contiguous:
        raise ValueError(f"flat_view: a C-contiguous 2-D array, not {a.shape}")
    return a.reshape(a.size)


@intrinsic
def _flat(typingctx, a):
    if not (isinstance(a, nt.Array) and a.ndim == 2 and a.layout == "C"):
        return None
    ret = a.copy(ndim=1, layout="C")

    def codegen(context, builder, signature, args):
        from numba.core import cgutils
        from numba.core.imputils import impl_ret_borrowed
        from numba.np.arrayobj import make_array, populate_array

        src = make_array(signature.args[0])(context, builder, args[0])
        dst = make_array(signature.return_type)(context, builder)
        rows, cols = cgutils.unpack_tuple(builder, src.shape)
        # a C array: its items are one item apart, row after row
        populate_array(dst, data=src.data, shape=[builder.mul(rows, cols)],
                       strides=[src.itemsize], itemsize=src.itemsize, meminfo=src.meminfo,
                       parent=src.parent)
        return impl_ret_borrowed(context, builder, signature.return_type, dst._getvalue())

    return ret(a), codegen


@nb.extending.overload(lone_column, jit_options={"forceinline": True, "_nrt": True})
def _lone_column_overload(a):
    # a (rows, 1) C array (the caller checks the shape): its flat view is its column
    if isinstance(a, nt.Array) and a.ndim == 2 and a.layout == "C":
        return lambda a: _flat(a)
    return None


@nb.extending.overload(flat_view, jit_options={"forceinline": True, "_nrt": True})
def _flat_view_overload(a):
    if isinstance(a, nt.Array) and a.ndim == 2 and a.layout == "C":
        return lambda a: _flat(a)
    return None


# The laws are compiled as separate functions marked always-inline at the LLVM level, so
# the tick of a combination is one function (numba's own IR-level inlining compiles many
# times slower, for no speed-up; left to LLVM's size heuristics, the RK4 stage and the
# plant law stay calls, the subject loop is not vectorised and a single trial runs
# about 1.6x slower).
# They are called from compiled code only, so they get no CPython or C entry wrapper
# (measured: a fresh process compiles its first three kernels in 22 s against 25 s).
# They are compiled once per argument type (:class:`_TypeDispatcher`).


class _TypeDispatcher(CPUDispatcher):
    """numba's dispatcher, compiled once per tuple of argument *types*.

    numba types a constant argument (an index such as ``S_W = 2``, a literal ``0``, a
    build's global ``NX``) as a literal of its value and compiles the callee for it, then
    again for the plain type at the next call site: in the first compile of the NN
    backstepping kernel three helpers twice, 0.9 s of 9 s. The laws inline into their
    caller, where LLVM propagates the constants anyway.
    """

    def get_call_template(self, args, kws):
        return super().get_call_template(tuple(nt.unliteral(a) for a in args),
                                         {k: nt.unliteral(v) for k, v in kws.items()})


def _by_type(**options):
    """``numba.njit(**options)`` with :class:`_TypeDispatcher`."""
    opts = dict(options, nopython=True, boundscheck=None)  # what njit sets
    return lambda fn: _TypeDispatcher(py_func=fn, locals={}, targetoptions=opts)


inline = _by_type(error_model="numpy", nogil=True, fastmath={"contract"}, forceinline=True,
                  no_cpython_wrapper=True, no_cfunc_wrapper=True)
# FMA contraction is the one liberty taken: results differ from an uncontracted
# evaluation in the last bits (well inside the tested 1e-9); a batch and its subjects
# alone stay identical because every subject runs through the same vector code.
plain = _by_type(error_model="numpy", nogil=True, _nrt=False, fastmath={"contract"},
                 forceinline=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)


class _SaveTolerantCache(FunctionCache):
    """numba's disk cache of one compiled function, except that a build it cannot save
    (a full or read-only cache folder) is used in this process only, with one warning,
    instead of failing the trial that compiled it (numba raises the OSError from the
    compile)."""

    def save_overload(self, sig, data):
        try:
            super().save_overload(sig, data)
        except OSError as exc:
            if not _CACHE_WARNED:
                _CACHE_WARNED.append(True)
                from nmes.errors import warn

                warn(f"numba's cache in {self._cache_path} could not be written "
                     f"({exc.strerror or exc}): compiled code is used by this process only")


_CACHE_WARNED: list = []


def require_compiler() -> None:
    """Refuse to build with numba's compiler switched off (``NUMBA_DISABLE_JIT=1``, set
    for debugging): the laws then run as Python, where the bit casts of vmath and the
    LLVM square root do not exist (it was an internal NotImplementedError)."""
    if _nb_config.DISABLE_JIT:
        from nmes.errors import NmesError

        raise NmesError("NUMBA_DISABLE_JIT is set: the engine runs its laws compiled "
                        "only; unset it")


def cached(**options):
    """``numba.njit(cache=True, **options)`` whose disk cache never fails a call
    (:class:`_SaveTolerantCache`)."""
    require_compiler()

    def decorate(fn):
        disp = nb.njit(cache=True, **options)(fn)
        disp._cache = _SaveTolerantCache(fn)  # what Dispatcher.enable_caching sets
        return disp

    return decorate


# LLVM's budget of run-time alias checks per vectorised loop (its default: 128). The RK4
# subject loop of a batch tick reads ~40 parameter rows and the input rows and writes
# the state rows, all numba arrays LLVM cannot prove apart; with the default it is not
# vectorised (measured: 2.3x slower per subject). The checks run once per loop entry.
ALIAS_CHECKS_BATCH, ALIAS_CHECKS_DEFAULT = 1024, 128


@contextlib.contextmanager
def batch_vectoriser():
    """Compile inside this block with LLVM's alias-check budget for batch loops.

    The setting is process-wide in LLVM, so it is held under numba's compiler lock and
    put back to LLVM's default on leaving: other code compiled in the process, and the
    single-subject builds (whose loops run once), see LLVM's default.
    """
    import llvmlite.binding as llvm
    from numba.core.compiler_lock import global_compiler_lock

    with global_compiler_lock:
        llvm.set_option("nmes", f"-vectorize-memory-check-threshold={ALIAS_CHECKS_BATCH}")
        try:
            yield
        finally:
            llvm.set_option("nmes", f"-vectorize-memory-check-threshold={ALIAS_CHECKS_DEFAULT}")


def rebind(fn, g: dict, jit=inline, name: str | None = None):
    """``fn``'s code with the globals ``g`` (and optionally a new name), compiled by ``jit``."""
    code = fn.__code__
    if name is not None:
        code = code.replace(co_name=name, co_qualname=name)
    return jit(types.FunctionType(code, g, code.co_name, fn.__defaults__))


def _fast_numpy() -> types.ModuleType:
    """A stand-in for ``numpy`` inside compiled laws: vmath's exp/sin/arctan/tanh/sqrt."""
    gv = dict(vars(vmath))
    gv["bits_to_float"] = _bits_to_float
    gv["float_to_bits"] = _float_to_bits
    gv["pow2"] = rebind(vmath.pow2, gv)
    gv["_octant"] = rebind(vmath._octant, gv)
    vexp = rebind(vmath.exp, gv)
    gv["exp"] = vexp
    m = types.ModuleType("nmes_engine_np")
    m.exp = vexp
    m.sin = rebind(vmath.sin, gv)
    m.cos = rebind(vmath.cos, gv)
    m.arctan = rebind(vmath.arctan, gv)
    m.tanh = rebind(vmath.tanh, gv)
    m.sqrt = inline(lambda x: _llvm_sqrt(x))
    for name in ("minimum", "maximum", "rint", "pi", "empty", "floor", "int64", "uint64",
                 "abs", "sign", "inf", "nan"):
        setattr(m, name, getattr(np, name))
    return m


FAST_NP = _fast_numpy()


_INLINED: dict = {}
_MODULE_GLOBALS: dict = {}


def law_globals(module) -> dict:
    """The globals of ``module`` with numpy replaced by :data:`FAST_NP` and the helper
    functions it lists in ``__inline__`` compiled for inlining (each with its own
    module's globals treated the same way). numba resolves globals when it compiles, so
    the dict is registered before its helpers are filled in (helpers may call helpers)."""
    g = _MODULE_GLOBALS.get(module.__name__)
    if g is None:
        g = dict(vars(module))
        g["np"] = FAST_NP
        _MODULE_GLOBALS[module.__name__] = g
        for name in getattr(module, "__inline__", ()):
            g[name] = inline_law(getattr(module, name))
    return g


def _globals_for(fn) -> dict:
    """The compile-time globals of ``fn``: its module's (:func:`law_globals`), plus the
    compiled laws a generated function binds (``__law_bindings__``, e.g. the two
    controllers of a composition)."""
    g = law_globals(inspect.getmodule(fn))
    extra = getattr(fn, "__law_bindings__", None)
    if extra:
        g = dict(g)
        g.update({k: inline_law(v) for k, v in extra.items()})
    return g


def inline_law(fn):
    """``fn`` compiled for calls from the tick, with its module's helpers compiled."""
    out = _INLINED.get(fn)
    if out is None:
        g = _globals_for(fn)
        out = _INLINED.get(fn)  # filling g may have compiled fn already
        if out is None:
            out = _INLINED[fn] = rebind(fn, g)
    return out


_COMPOSED: dict = {}


def compose(template, **laws):
    """``template`` with the laws it calls by name bound (``__law_bindings__``): a law
    built from other laws (a wrapper, a blend of two controllers), one function per
    binding, named after them so that each has its own compiled build and cache entry."""
    key = (template, tuple(sorted(laws.items())))
    fn = _COMPOSED.get(key)
    if fn is None:
        name = "_".join([template.__name__.strip("_")] + [v.__name__ for v in laws.values()])
        code = template.__code__.replace(co_name=name, co_qualname=name)
        fn = types.FunctionType(code, template.__globals__, name)
        fn.__module__ = template.__module__
        fn.__law_bindings__ = dict(laws)
        _COMPOSED[key] = fn
    return fn


_STANDALONE: dict = {}


def compiled(fn):
    """``fn`` compiled on its own (cached on disk), for calls from Python."""
    out = _STANDALONE.get(fn)
    if out is None:
        g = _globals_for(fn)
        name = f"{fn.__name__}_{source_tag(fn)}"
        out = rebind(fn, g, cached(error_model="numpy", nogil=True,
                                   fastmath={"contract"}), name)
        _STANDALONE[fn] = out
    return out


def source_tag(*objs) -> str:
    """A short hash of the sources of ``objs`` (functions or modules), of vmath and of
    this module.

    numba's disk cache keys on a function's name and file only; compiled functions that
    inline other modules' sources are named after this tag so that a changed source
    never loads a stale build.
    """
    h = hashlib.sha1()
    mods: dict = {}
    # this module too: how the laws are compiled (inlining, LLVM settings) is in it
    for o in (vmath, inspect.getmodule(source_tag), *objs):
        _collect_modules(o, mods)
        h.update(getattr(o, "__qualname__", "").encode())
    for name in sorted(mods):
        h.update(inspect.getsource(mods[name]).encode())
    return h.hexdigest()[:10]


def _collect_modules(o, mods: dict) -> None:
    """The modules whose sources a compiled ``o`` contains: its own, those of the helpers
    its module lists in ``__inline__`` and of the laws it binds, recursively."""
    mod = o if isinstance(o, types.ModuleType) else inspect.getmodule(o)
    for v in (getattr(o, "__law_bindings__", None) or {}).values():
        _collect_modules(v, mods)
    if mod is None or mod.__name__ in mods:
        return
    mods[mod.__name__] = mod
    for name in getattr(mod, "__inline__", ()):
        _collect_modules(getattr(mod, name), mods)

"""numba as every component compiles with it: `kernel`, numba's njit with its on-disk cache.

Two things differ from a bare `numba.njit(cache=True)`:

- A kernel that calls kernels of other files names their modules in `depends`, and its cache is
  stale when any of those files changes, not only its own: numba's cache checks the source of
  the function it caches and nothing else (numba/numba#8396, not merged), so without it, after
  an edit of world/arena.py the world's ray kernel would go on running the old
  point_segment_distance compiled into it. The check is a cache locator (numba's own extension
  point, numba.core.caching) that adds the dependencies' content hashes to the stamp numba
  compares; the cached code itself is numba's as always.
- numba is imported without its probe for scipy's BLAS: at the first compilation (or cache load)
  numba imports scipy.linalg to offer np.dot and np.linalg in compiled code, which costs ~13 MB
  of resident memory and 0.1-0.3 s of start-up, and no kernel of this project uses either. The
  probe is answered "no BLAS" by hiding scipy.linalg's BLAS modules while numba's array-math
  module is first imported, and they are unhidden at once (a later import of scipy.linalg, or a
  compiled np.dot, which asks for BLAS again, works as usual). When scipy.linalg is already
  imported nothing is hidden.

Compiler options are numba's defaults for every kernel (no fastmath, error_model "python"): a
kernel and the compiled steps that call it compute the same doubles.

`address(kernel, signature)` and `caller(signature)` let compiled code call kernels chosen at
run time (a task's sensor groups, world/sensors.py): the kernels' addresses are data (an int64
array) to the compiled loop that calls them, so its cache holds whatever the kernels, each
kernel's cache checks its own file, and a call costs what a compiled call costs.

`bound(kernel, *args)` is the kernel's compiled function for the types of `args`
(Dispatcher.get_overload): calling it skips numba's choice of a compiled version by the
arguments' types, a few hundred nanoseconds a call for a kernel of 30-40 arguments, for a caller
that passes the same objects every time (the inline tick's two compiled calls).
"""

from __future__ import annotations

import hashlib
import sys
from collections.abc import Callable, Sequence
from types import ModuleType

_BLAS = ("scipy.linalg.cython_blas", "scipy.linalg.cython_lapack")


def _import_numba() -> None:
    if "numba.np.arraymath" in sys.modules or "scipy.linalg" in sys.modules:
        return
    hidden = [name for name in _BLAS if name not in sys.modules]
    for name in hidden:
        sys.modules[name] = None  # import raises ImportError: numba records "no BLAS"
    try:
        import numba.np.arraymath  # noqa: F401  (its import runs the probe)
    finally:
        for name in hidden:
            if name in sys.modules and sys.modules[name] is None:
                del sys.modules[name]


_import_numba()

import numba  # noqa: E402
from numba.core import caching  # noqa: E402

_IMPL = getattr(caching, "CacheImpl", None) or caching._CacheImpl  # renamed in numba 0.68
_DEPENDS: dict[Callable, tuple[str, ...]] = {}
"""Python function -> the source files its cache also depends on."""


def _file_hash(path: str) -> bytes:
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).digest()


class _DependentLocator(caching._CacheLocator):
    """numba's locator for the function (where its cache lives, how it is told apart), with the
    content hashes of the files it depends on added to its source stamp."""

    def __init__(self, inner: caching._CacheLocator, files: tuple[str, ...]) -> None:
        self._inner = inner
        self._files = files

    @classmethod
    def from_function(cls, py_func, py_file):
        files = _DEPENDS.get(py_func)
        if files is None:
            return None
        for other in _IMPL._locator_classes:
            if other is not cls:
                inner = other.from_function(py_func, py_file)
                if inner is not None:
                    return cls(inner, files)
        return None

    def ensure_cache_path(self) -> None:
        self._inner.ensure_cache_path()

    def get_cache_path(self) -> str:
        return self._inner.get_cache_path()

    def get_disambiguator(self) -> str:
        return self._inner.get_disambiguator()

    def get_source_stamp(self):
        return (self._inner.get_source_stamp(), tuple(_file_hash(f) for f in self._files))


if _DependentLocator not in _IMPL._locator_classes:
    _IMPL._locator_classes.insert(0, _DependentLocator)


def kernel(func: Callable | None = None, *, depends: Sequence[ModuleType] = ()) -> Callable:
    """`func` compiled by numba (nopython, cached on disk), its cache also checked against the
    source of the modules in `depends` (those whose kernels it calls). As a decorator:
    `@kernel` or `@kernel(depends=(arena,))`."""
    def compile_(f: Callable) -> Callable:
        if depends:
            _DEPENDS[f] = tuple(sorted({m.__file__ for m in depends}))
        return numba.njit(cache=True)(f)

    return compile_ if func is None else compile_(func)


def bound(dispatcher, *args) -> Callable:
    """`dispatcher`'s compiled function for the numba types of `args` (loaded from the cache or
    compiled now). Call it only with arguments of exactly those types: it does not check them."""
    signature = tuple(numba.typeof(a) for a in args)
    dispatcher.compile(signature)
    return dispatcher.get_overload(signature)


def address(dispatcher, signature: tuple) -> int:
    """The address of `dispatcher`'s compiled function for the numba argument types `signature`
    (compiled now, or loaded from the cache), to be called from compiled code by
    `caller(signature)`. It stays valid while the dispatcher lives. The function must return
    nothing (a kernel that fills arrays)."""
    signature = tuple(signature)
    dispatcher.compile(signature)
    result = dispatcher.overloads[signature]
    if result.signature.return_type != numba.types.none:
        raise TypeError(f"{dispatcher.py_func.__qualname__} returns "
                        f"{result.signature.return_type}; a kernel called by address returns nothing")
    return result.library.get_pointer_to_function(result.fndesc.llvm_func_name)


def caller(signature: tuple) -> Callable:
    """An intrinsic `call(address, args)` for compiled code: calls the function at `address` (an
    int64 from `address(kernel, signature)`) with the tuple `args`, whose types must be exactly
    `signature` (a compile-time error otherwise), and passes its exception on. A compiled loop
    over kernels chosen at run time (the world's sensor groups) is then one compiled function,
    cached once whatever the kernels: they are data to it, as numba's own first-class functions
    are, without their ~9 us of unboxing per call."""
    from numba.core import cgutils
    from numba.core.errors import TypingError
    from numba.extending import intrinsic

    signature = tuple(signature)
    none = numba.types.none

    @intrinsic
    def call(typingctx, address, args):
        if not isinstance(address, numba.types.Integer) or \
                not isinstance(args, numba.types.BaseTuple) or tuple(args.types) != signature:
            raise TypingError(f"call(address, args): args {args} are not of the types {signature}")

        def codegen(context, builder, sig, llargs):
            pointer = builder.inttoptr(llargs[0], context.call_conv.get_function_type(
                none, signature).as_pointer())
            values = cgutils.unpack_tuple(builder, llargs[1], len(signature))
            status, _ = context.call_conv.call_function(builder, pointer, none, signature, values)
            with cgutils.if_unlikely(builder, status.is_error):
                context.call_conv.return_status_propagate(builder, status)
            return context.get_dummy_value()

        return none(address, args), codegen

    return call

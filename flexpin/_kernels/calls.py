"""Calls between compiled kernels through the callee's address, so that compiling a caller does
not compile its callee again.

numba links a compiled callee's LLVM code into every caller and optimises and assembles the
whole again: a kernel's compilation repeats the work of everything it calls, level after level.
On the 2-core machine the step loop :func:`~flexpin._kernels.rosenbrock.integrate` took 36 s with
all of its callees already compiled and cached, most of it spent on their code.

:func:`call_kernel` calls a kernel through a pointer instead.  At the caller's compilation it types
the call (which compiles the callee or loads it from numba's cache, as a direct call does) but
links nothing.  The caller keeps the callee's address in a variable of its own, zero in every
process that loads the caller; the first call resolves it with :func:`jit_address` (under the
GIL, by the callee's module, name and signature, so the cached caller holds no process-specific
value) and later calls only load it.  The call itself uses numba's calling convention, so arrays,
records and tuples pass as in a direct call, a new reference is returned, and an exception the
callee raises propagates to the caller.

What a boundary costs at run time: the callee is not inlined into the caller, and the callee counts a
reference to each array of its arguments on entry and exit, which inlined code may not.  Use it where a callee is large and its
caller large too, not on small helpers.
"""

from __future__ import annotations

import importlib

import numba
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.core.errors import TypingError
from numba.core.extending import intrinsic
from numba.core.typing import signature

__all__ = ["call_kernel", "call_kernel_returning", "jit_address", "kept_until_here", "kernel_only", "unowned"]


#: ``@kernel_only``: numba's ``njit(cache=True)`` for a kernel that only other kernels call (through
#: :func:`call_kernel` or directly), without the CPython and C wrappers numba builds for a call from
#: Python.  For a kernel of the packed plant or law (NamedTuples of a hundred arrays) the
#: wrappers' unboxing code was a third of its compilation (law_jacobian 5.7 -> 3.7 s).  Calling
#: such a kernel from Python crashes the interpreter: ``tests/kernels/test_calls.py`` checks that
#: no module outside the kernels does.
kernel_only = numba.njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)


def jit_address(module: str, qualname: str, sig) -> int:
    """The address of kernel ``module.qualname`` compiled for ``sig`` (numba's calling convention),
    compiling it or loading it from numba's cache if this process has not yet.

    Parameters
    ----------
    module, qualname : str
        Where the kernel (a numba dispatcher) is defined.
    sig : numba.core.typing.Signature
        The signature the caller was compiled against.

    Returns
    -------
    int
        The entry point's address.
    """
    kernel = importlib.import_module(module)
    for part in qualname.split("."):
        kernel = getattr(kernel, part)
    args = tuple(sig.args)
    if args not in kernel.overloads:
        # by the argument types alone, as a direct call compiles it: that is the key of numba's
        # cache index (a full signature would miss what a direct call cached, and compile again)
        kernel.compile(args)
    cres = kernel.overloads[args]
    if cres.signature.return_type != sig.return_type:
        raise TypeError(
            f"{module}.{qualname}{args}: returns {cres.signature.return_type}, its caller was compiled "
            f"for {sig.return_type}; clear the kernel cache (flexpin compile --force)"
        )
    return cres.library.get_pointer_to_function(cres.fndesc.llvm_func_name)


def _resolve_address(context, builder, slot, module: str, qualname: str, sig) -> None:
    """Store :func:`jit_address` of the callee in ``slot`` (acquiring the GIL for the call); on an
    exception, return it from the compiled caller."""
    mod = builder.module
    pyapi = context.get_python_api(builder)
    gil = pyapi.gil_ensure()
    helper_module = pyapi.import_module(context.insert_const_string(mod, __name__))
    with builder.if_then(cgutils.is_null(builder, helper_module), likely=False):
        pyapi.gil_release(gil)
        context.call_conv.return_exc(builder)
    helper = pyapi.object_getattr_string(helper_module, "jit_address")
    pyapi.decref(helper_module)
    args = (
        pyapi.string_from_string(context.insert_const_string(mod, module)),
        pyapi.string_from_string(context.insert_const_string(mod, qualname)),
        pyapi.unserialize(pyapi.serialize_object(sig)),
    )
    address = pyapi.call_function_objargs(helper, args)
    for obj in (helper, *args):
        pyapi.decref(obj)
    with builder.if_then(cgutils.is_null(builder, address), likely=False):
        pyapi.gil_release(gil)
        context.call_conv.return_exc(builder)
    builder.store(pyapi.long_as_voidptr(address), slot)
    pyapi.decref(address)
    pyapi.gil_release(gil)


def _codegen(callee_sig, module: str, qualname: str, star: int):
    """The code of a call through the callee's address: the arguments are the ``star``-th argument
    of the intrinsic (numba packs ``*args`` into one aggregate), cast to ``callee_sig``'s."""

    def codegen(context, builder, sig, llargs):
        have_types = sig.args[star].types
        values = [
            context.cast(builder, builder.extract_value(llargs[star], i), have, want)
            for i, (have, want) in enumerate(zip(have_types, callee_sig.args))
        ]
        for omitted in callee_sig.args[len(have_types) :]:  # defaults of the callee the call left out
            values.append(context.get_constant_generic(builder, omitted, omitted.value))
        mod = builder.module
        voidptr = ir.IntType(8).as_pointer()
        slot = ir.GlobalVariable(mod, voidptr, name=mod.get_unique_name(f"flexpin.call.{qualname}"))
        slot.linkage = "internal"
        slot.initializer = ir.Constant(voidptr, None)
        with builder.if_then(cgutils.is_null(builder, builder.load(slot)), likely=False):
            _resolve_address(context, builder, slot, module, qualname, callee_sig)
        fnty = context.call_conv.get_function_type(callee_sig.return_type, callee_sig.args)
        callee = builder.bitcast(builder.load(slot), fnty.as_pointer())
        status, result = context.call_conv.call_function(
            builder, callee, callee_sig.return_type, callee_sig.args, values
        )
        with cgutils.if_unlikely(builder, status.is_error):
            context.call_conv.return_status_propagate(builder, status)
        return result

    return codegen


def _where(kernel) -> tuple[str, str]:
    """(module, qualname) of a kernel, by which the first call finds it."""
    py_func = kernel.py_func
    if "<locals>" in py_func.__qualname__:
        raise TypingError(
            f"call_kernel: {py_func.__qualname__} is defined in a function; define the kernel at module level"
        )
    return py_func.__module__, py_func.__qualname__


@intrinsic
def _call_kernel(typingctx, kernel, *args):
    if not isinstance(kernel, types.Dispatcher):
        return None
    template = kernel.get_call_type(typingctx, args, {})  # compiles (or loads) the callee
    callee_sig = signature(template.return_type, *template.args)
    module, qualname = _where(kernel.dispatcher)
    return signature(callee_sig.return_type, kernel, types.StarArgTuple(args)), _codegen(
        callee_sig, module, qualname, 1
    )


def call_kernel_returning(kernel, returns):
    """``call(arg, ...)``: :func:`call_kernel` of ``kernel`` whose return type ``returns(argument
    types)`` gives, so that typing the call compiles nothing.  The caller can then be compiled
    before the callee, or beside it in another process; the callee is compiled (or loaded from
    numba's cache) at the caller's first call, for the arguments' types (literals as their plain
    types), and :func:`jit_address` checks that it returns the declared type.

    Parameters
    ----------
    kernel : numba Dispatcher
        Defined at module level.
    returns : callable
        ``returns(tuple of numba types) -> numba type``.

    Returns
    -------
    callable
        An intrinsic for compiled code (with numba's JIT disabled, a plain call of ``kernel``).
    """
    if numba.config.DISABLE_JIT:
        return kernel
    module, qualname = _where(kernel)

    @intrinsic
    def call(typingctx, *args):
        argtypes = tuple(types.unliteral(a) for a in args)
        ret = returns(argtypes)
        known = kernel.overloads.get(argtypes)
        if known is not None and known.signature.return_type != ret:
            raise TypingError(
                f"call_kernel_returning: {qualname}{argtypes} returns {known.signature.return_type}, "
                f"its declared return type is {ret}: correct the declaration"
            )
        return signature(ret, types.StarArgTuple(args)), _codegen(signature(ret, *argtypes), module, qualname, 0)

    return call


def _call_directly(kernel, *args):
    return kernel(*args)


#: ``call_kernel(kernel, arg, ...)``: ``kernel(arg, ...)`` through its address (in compiled code;
#: with numba's JIT disabled, a plain call)
call_kernel = _call_directly if numba.config.DISABLE_JIT else _call_kernel


def _strip_owner(context, builder, ty, val):
    """``val`` of type ``ty`` with the meminfo and parent of every array in it set to null."""
    if isinstance(ty, types.Array):
        ary = context.make_array(ty)(context, builder, value=val)
        ary.meminfo = cgutils.get_null_value(ary.meminfo.type)
        ary.parent = cgutils.get_null_value(ary.parent.type)
        return ary._getvalue()
    if isinstance(ty, types.BaseTuple):
        vals = [_strip_owner(context, builder, t, builder.extract_value(val, i)) for i, t in enumerate(ty.types)]
        return context.make_tuple(builder, ty, vals)
    return val


@intrinsic
def _unowned(typingctx, x):
    """``unowned(x)``: ``x`` (an array, or a tuple or NamedTuple of arrays, nested) with every
    array's reference to its owner cleared — the same data, type and shapes, seen as borrowed.

    numba counts a reference to each array a compiled call receives, on entry and on exit, with an
    atomic increment and decrement of the array's owner; the packed plant and law are NamedTuples
    of about a hundred arrays, so every call of a kernel that takes them costs some two hundred
    atomic operations (perf on the adaptive paper run: 13.1 % of the samples in those two
    instructions; 7.1 % with the step loop's arguments borrowed, the run about 1.5 % faster).  An
    array without an owner costs a null test instead.  Use it only on arguments that the caller
    keeps alive for the whole call (a kernel's arguments from Python are), and never return such an
    array, or a view of one, to Python: it would not keep its data alive
    (``tests/kernels/test_borrowed_arguments.py`` checks what the kernels that use it return).
    Leaves that are not arrays (numbers, and any reference-counted value such as a typed list)
    pass through unchanged, with the new reference numba expects of an intrinsic's result.
    """

    def codegen(context, builder, sig, args):
        out = _strip_owner(context, builder, sig.args[0], args[0])
        # numba takes an intrinsic's result as a new reference: count one for the leaves that keep
        # their owners (a no-op on the stripped arrays)
        context.nrt.incref(builder, sig.return_type, out)
        return out

    return x(x), codegen


@intrinsic
def _kept_until_here(typingctx, x):
    """``kept_until_here(x)``: no code, a use of ``x`` (an array or a tuple of arrays) at this point.

    A kernel that works on :func:`unowned` views of its own scratch arrays calls it after their
    last use, with the arrays themselves: numba frees an array after the last use of the variable
    that owns it, so the owners must live until the views are done.
    """

    def codegen(context, builder, sig, args):
        return context.get_dummy_value()

    return types.none(x), codegen


def _same(x):
    return x


def _nothing(x):
    return None


#: ``unowned(x)`` in compiled code (:func:`_unowned`); with numba's JIT disabled, ``x`` itself
unowned = _same if numba.config.DISABLE_JIT else _unowned

#: ``kept_until_here(x)`` in compiled code (:func:`_kept_until_here`); with numba's JIT disabled, nothing
kept_until_here = _nothing if numba.config.DISABLE_JIT else _kept_until_here

"""A minimal DLPack producer for the bridge tests: any object with ``__dlpack__`` and
``__dlpack_device__`` that is neither a warp array nor a torch tensor."""


class DLPackProducer:
    """Wraps an array ``a`` that implements the DLPack protocol and exposes only that protocol."""

    def __init__(self, a):
        self.a = a

    def __dlpack__(self, **kw):
        return self.a.__dlpack__(**kw)

    def __dlpack_device__(self):
        return self.a.__dlpack_device__()

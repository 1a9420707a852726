"""Design to a specification: the tolerance chooses the weights, the limits the timing
(docs/method.md, "Design to a specification").

`lqtrack.design(...)` calls lqtrack.design.api.design: this package is itself callable, so that
the name stays the function's whether or not the package has been imported.
"""

import sys
import types
from typing import Any


class _CallablePackage(types.ModuleType):
    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        from lqtrack.design.api import design

        return design(*args, **kwargs)


sys.modules[__name__].__class__ = _CallablePackage

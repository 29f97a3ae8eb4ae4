# Copyright 2026 The dcmotor_observer authors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""Errors of bad input: each names the parameter (or field), the value and the rule.

The core raises :class:`FieldError` with its own field name (``MotorParameters.Rt``);
the message shows the parameter name a user writes (``motor.armature_resistance``),
looked up when the message is made in :data:`dcmotor_observer.params.schema.PARAMETER_OF`,
the one place where the two are mapped. This module imports nothing of the package at
load, so that every layer can raise it. A FieldError is a ValueError, so callers that
catch ValueError (the CLI, the nodes) report it the same way.
"""

from typing import Any


class FieldError(ValueError):
    """A value that breaks a rule: ``field``, ``value`` and ``rule`` in words."""

    def __init__(self, field: str, value: Any, rule: str):
        """Keep the parts; the message is built from them."""
        self.field, self.value, self.rule = field, value, rule
        super().__init__(self.message())

    @property
    def parameter(self) -> str:
        """Return the parameter name of the field (the field itself when it has none)."""
        from .params.schema import PARAMETER_OF  # the catalogue names it (see the module)
        return PARAMETER_OF.get(self.field, self.field)

    def message(self) -> str:
        """Return '<parameter>: <value> <rule>'."""
        return f'{self.parameter}: {self.value!r} {self.rule}'

    def __str__(self) -> str:
        """Return the message."""
        return self.message()


def eigenvalues_text(eigenvalues, digits: int = 6) -> str:
    """Return [[re, im], ...] as '-1, -2+3j, -2-3j' (the one formatting of eigenvalues)."""
    return ', '.join(f'{re:.{digits}g}' + (f'{im:+.{digits}g}j' if im else '')
                     for re, im in eigenvalues)

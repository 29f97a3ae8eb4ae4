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


"""Bags and messages: MCAP, CDR, CSV text.

:mod:`.bag` is the face of MCAP bags (:class:`~.bag.BagWriter`, :class:`~.bag.BagReader`,
the message types and QoS); its parts: :mod:`.mcap_write` (the MCAP file written),
:mod:`.mcap_read` (messages in log-time order, damage), :mod:`.column_read` and
:mod:`.columns` (Float64/JointState topics as numpy blocks), :mod:`.mcap_records` (record
layouts, summary, chunks) and :mod:`.folder` (the bag folder). :mod:`.cdr` (CDR in bulk),
:mod:`.csvtext`. Topic names and message types live here; nothing of the core is imported.
"""

__all__ = ['bag', 'cdr', 'column_read', 'columns', 'csvtext', 'folder', 'mcap_read',
           'mcap_records', 'mcap_write']

"""The view cache: static views and agent sprites, one cache per process shared by its controllers.

:class:`~colman.sim.embedded.controller.world.Snapshot` reads and writes it;
:class:`~colman.sim.embedded.controller.controller.EmbeddedController` takes its share with :func:`process_views`.
What a view's key holds, and why sharing changes no pixel, is
:class:`~colman.sim.embedded.controller.table.ObjectTable`'s ``static_key``.
"""

from __future__ import annotations

import itertools
import weakref
from collections import OrderedDict
from collections.abc import Callable

from colman.sim.embedded.rendering.buffers import View
from colman.sim.embedded.rendering.sprites import Sprite

#: Bytes of other-agent sprites a cache keeps (84x84: ~190 pixels, ~3 kB a sprite; 20,000 sprites ~60 MB).
SPRITE_BYTES = 64 * 2**20
#: Bytes of TV sprites a cache keeps (84x84: ~180 pixels, ~3 kB; two static rooms' poses ~2,000 sprites ~6 MB).
TV_SPRITE_BYTES = 32 * 2**20
#: Distinct moving-object contents a cache remembers the ids of (one per episode with a new TV placement).
CONTENTS = 4096


class ViewCache:
    """LRU of static views keyed by (static layout, resolution, pose), bounded in bytes; and agent sprites.

    ``agent_sprites`` holds other agents' bodies by the pair of poses (see
    :meth:`~colman.sim.embedded.controller.world.Snapshot.agent_sprite`); a body does not depend on the room, so they
    outlive episodes and scenes (``SPRITE_BYTES``; cleared when full). ``tv_sprites`` holds the moving objects' (the
    TV's) sprites by their content and the exact pose, for contents that come back (a static scene's own TV, episode
    after episode; see :meth:`content_id`), so a new episode's layers paste them instead of drawing them again
    (``TV_SPRITE_BYTES``; cleared when full).
    A controller takes its cache from :func:`process_views`.
    """

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max_bytes
        self.bytes = 0
        self.data: OrderedDict[tuple, View] = OrderedDict()
        self.sizes: dict[tuple, int] = {}
        self.hits = self.misses = 0
        self.agent_sprites: dict[tuple, Sprite | None] = {}
        self.sprite_bytes = 0
        self.tv_sprites: dict[tuple, Sprite | None] = {}
        self.tv_bytes = 0
        self.contents: dict[tuple, int] = {}  # moving-object content -> its id (content_id)

    def get(self, key: tuple) -> View | None:
        v = self.data.get(key)
        if v is not None:
            self.data.move_to_end(key)
            self.hits += 1
        else:
            self.misses += 1
        return v

    def put(self, key: tuple, view: View, nbytes: int | None = None) -> None:
        """Store a view; ``nbytes`` = 0 for a view that is another entry's object (costs no memory)."""
        if self.max_bytes <= 0:
            return
        n = view.nbytes if nbytes is None else nbytes
        self.data[key] = view
        self.sizes[key] = n
        self.bytes += n
        self._trim()

    def _trim(self) -> None:
        while self.bytes > self.max_bytes and self.data:
            old, _ = self.data.popitem(last=False)
            self.bytes -= self.sizes.pop(old)

    def resize(self, delta: int) -> None:
        """Grow (or shrink) the byte budget by ``delta``; shrunk to nothing, the cache lets go of everything."""
        self.max_bytes = max(self.max_bytes + delta, 0)
        self._trim()
        if self.max_bytes == 0:
            self.clear()

    def put_sprite(self, key: tuple, sprite: Sprite | None) -> None:
        n = 100 if sprite is None else sprite.nbytes
        if self.sprite_bytes + n > SPRITE_BYTES:
            self.agent_sprites.clear()
            self.sprite_bytes = 0
        self.agent_sprites[key] = sprite
        self.sprite_bytes += n

    def content_id(self, content: tuple) -> tuple[int, bool]:
        """A small id for a moving-object content (what a TV sprite's pixels depend on besides camera and pose).

        Also says whether the content was met before: only then are its sprites kept (a dynamic episode's new
        TV placement is never seen again, and keeping its sprites would only churn the store). Ids are never
        reused (one count for the process, not per cache), so forgetting contents (``CONTENTS``, ``clear``) or
        an id kept from another cache can cost hits but never give a wrong sprite.
        """
        cid = self.contents.get(content)
        if cid is not None:
            return cid, True
        if len(self.contents) >= CONTENTS:
            self.contents.clear()
        cid = self.contents[content] = next(_CONTENT_IDS)
        return cid, False

    def put_tv_sprite(self, key: tuple, sprite: Sprite | None) -> None:
        if self.max_bytes <= 0:
            return
        n = 100 if sprite is None else sprite.nbytes
        if self.tv_bytes + n > TV_SPRITE_BYTES:
            self.tv_sprites.clear()
            self.tv_bytes = 0
        self.tv_sprites[key] = sprite
        self.tv_bytes += n

    def clear(self) -> None:
        self.data.clear()
        self.sizes.clear()
        self.bytes = 0
        self.agent_sprites.clear()
        self.sprite_bytes = 0
        self.tv_sprites.clear()
        self.tv_bytes = 0
        self.contents.clear()


_CONTENT_IDS = itertools.count()
_PROCESS_VIEWS: ViewCache | None = None


def process_views(nbytes: int, owner: object) -> tuple[ViewCache, Callable[[], object]]:
    """The process's view cache, its budget grown by ``nbytes`` while ``owner`` (a controller) holds its share.

    Every controller of a process reads and writes the same views: the batched learner's N environments, or a
    worker's train and validation environments, render a pose of a room once for all of them, and the budget is the
    sum of their ``cacheMB`` (N environments on the 20 training rooms keep all of their views where N private caches
    would each re-render them). Views are keyed by what their pixels depend on (the ``static_key`` of
    :class:`~colman.sim.embedded.controller.table.ObjectTable`), so sharing changes no pixel. ``nbytes`` 0 gives a
    private cache that keeps nothing.

    Returns the cache and the call that gives the share back (run at most once; also when ``owner`` is collected).
    A process made by fork starts with a copy of its parent's views, its own from then on.
    """
    global _PROCESS_VIEWS
    if nbytes <= 0:
        return ViewCache(0), lambda: None
    if _PROCESS_VIEWS is None:
        _PROCESS_VIEWS = ViewCache(0)
    cache = _PROCESS_VIEWS
    cache.resize(nbytes)
    return cache, weakref.finalize(owner, cache.resize, -nbytes)

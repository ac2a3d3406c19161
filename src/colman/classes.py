"""The 50 object classes of COLMAN's CLIP experiments, with names that match AI2-THOR object types.

The order is the order of the 50-d CLIP text feature and of the fine-tuning targets; do not reorder.
"""

from __future__ import annotations

CLASSES: tuple[str, ...] = (
    "Floor", "Painting", "Book", "Box", "Curtains", "Statue", "Laptop", "Television", "HousePlant", "TissueBox",
    "CreditCard", "Plate", "KeyChain", "GarbageCan", "FloorLamp", "Vase", "DeskLamp", "Pencil", "Pillow", "Bowl",
    "RemoteControl", "Watch", "Pen", "Newspaper", "Window", "LightSwitch", "SideTable", "Drawer", "ArmChair",
    "DiningTable", "CoffeeTable", "Shelf", "TVStand", "Sofa", "Chair", "WateringCan", "Boots", "CellPhone", "Ottoman",
    "Desk", "Safe", "Dresser", "Cabinet", "ShelvingUnit", "Mirror", "DogBed", "Candle", "RoomDecor", "Stool", "Blinds",
)  # fmt: skip

CLASS_INDEX: dict[str, int] = {name: i for i, name in enumerate(CLASSES)}


def prompt_name(cls: str) -> str:
    """Human words for a class: 'TVStand' -> 'tv stand', 'HousePlant' -> 'house plant'."""
    special = {"TVStand": "tv stand", "CellPhone": "cell phone", "KeyChain": "key chain"}
    if cls in special:
        return special[cls]
    out = []
    for i, ch in enumerate(cls):
        if ch.isupper() and i and not cls[i - 1].isupper():
            out.append(" ")
        out.append(ch.lower())
    return "".join(out)


def prompts(template: str = "a photo of a {}") -> list[str]:
    """The 50 class prompts in class order, e.g. 'a photo of a tv stand'.

    The template is CLIP's usual one, colman's choice: the paper gives no prompt wording, and the COLMAN code
    prompted with the bare class names."""
    return [template.format(prompt_name(c)) for c in CLASSES]


#: Classes a FurnLift episode can name as its target (``--target``): objects that stand on the floor, that two
#: people would carry together, and that the embedded rooms hold. Left out: the room itself (Floor, Window,
#: Curtains, Blinds, LightSwitch), what hangs on or is built into a wall (Painting, Mirror, Shelf, Drawer), what
#: one hand carries (Book, Pen, CellPhone, ...), and the big furniture that, placed at a random floor spot, would
#: cut the room apart (Sofa, DiningTable, Desk, Dresser, Cabinet, ShelvingUnit, TVStand). docs/task.md says more.
LIFTABLE: tuple[str, ...] = (
    "Television", "ArmChair", "CoffeeTable", "Ottoman", "FloorLamp", "Safe", "Box", "GarbageCan",
    "SideTable", "HousePlant", "DogBed", "Stool",
)  # fmt: skip

#: The default split of the liftable classes (``--target-split``): trained on the seen ones, each unseen class has
#: a seen relative in shape or place (SideTable ~ CoffeeTable, Stool ~ Ottoman, HousePlant ~ FloorLamp in a
#: corner, DogBed ~ Box, low on the floor), so the unseen ones ask whether the text names carry over.
SEEN_TARGETS: tuple[str, ...] = LIFTABLE[:8]
UNSEEN_TARGETS: tuple[str, ...] = LIFTABLE[8:]
DEFAULT_TARGET = "Television"


def target_prompt(cls: str, template: str = "a photo of a {}") -> str:
    """The text that names a target class to a policy: the class's CLIP prompt (``prompts`` above)."""
    return template.format(prompt_name(cls))

"""The label vocabulary: ProcTHOR object types in plain words a language model reads well.

One table for every service: perception labels detections with these words, episodes name their
target with them, and the ranker sees only them. `label_of` also accepts types missing here by
splitting their CamelCase name.
"""

from __future__ import annotations

import re

LABELS: dict[str, str] = {
    "AlarmClock": "alarm clock",
    "AluminumFoil": "aluminum foil",
    "Apple": "apple",
    "ArmChair": "armchair",
    "BaseballBat": "baseball bat",
    "BasketBall": "basketball",
    "Bed": "bed",
    "Blinds": "blinds",
    "Book": "book",
    "Boots": "boots",
    "Bottle": "bottle",
    "Bowl": "bowl",
    "Box": "box",
    "Bread": "bread",
    "ButterKnife": "butter knife",
    "CD": "cd",
    "Candle": "candle",
    "Cart": "cart",
    "CellPhone": "cell phone",
    "Chair": "chair",
    "Cloth": "cloth",
    "ClothesDryer": "clothes dryer",
    "CoffeeMachine": "coffee machine",
    "CoffeeTable": "coffee table",
    "CounterTop": "countertop",
    "CreditCard": "credit card",
    "Cup": "cup",
    "Desk": "desk",
    "DeskLamp": "desk lamp",
    "Desktop": "desktop computer",
    "DiningTable": "dining table",
    "DishSponge": "dish sponge",
    "DogBed": "dog bed",
    "Doorframe": "door frame",
    "Doorway": "doorway",
    "Dresser": "dresser",
    "Dumbbell": "dumbbell",
    "Egg": "egg",
    "Faucet": "faucet",
    "FloorLamp": "floor lamp",
    "Footstool": "footstool",
    "Fork": "fork",
    "Fridge": "refrigerator",
    "GarbageBag": "garbage bag",
    "GarbageCan": "garbage can",
    "HandTowel": "hand towel",
    "HandTowelHolder": "hand towel holder",
    "HousePlant": "house plant",
    "Kettle": "kettle",
    "KeyChain": "key chain",
    "Knife": "knife",
    "Ladle": "ladle",
    "Laptop": "laptop",
    "LaundryHamper": "laundry hamper",
    "Lettuce": "lettuce",
    "LightSwitch": "light switch",
    "Microwave": "microwave",
    "Mug": "mug",
    "Newspaper": "newspaper",
    "Ottoman": "ottoman",
    "Painting": "painting",
    "Pan": "pan",
    "PaperTowelRoll": "paper towel roll",
    "Pen": "pen",
    "Pencil": "pencil",
    "PepperShaker": "pepper shaker",
    "Pillow": "pillow",
    "Plate": "plate",
    "Plunger": "plunger",
    "Pot": "pot",
    "Potato": "potato",
    "RemoteControl": "remote control",
    "RoomDecor": "room decor",
    "Safe": "safe",
    "SaltShaker": "salt shaker",
    "ScrubBrush": "scrub brush",
    "ShelvingUnit": "shelving unit",
    "ShowerCurtain": "shower curtain",
    "ShowerHead": "shower head",
    "SideTable": "side table",
    "Sink": "sink",
    "SoapBar": "bar of soap",
    "SoapBottle": "soap bottle",
    "Sofa": "sofa",
    "Spatula": "spatula",
    "Spoon": "spoon",
    "SprayBottle": "spray bottle",
    "Statue": "statue",
    "Stool": "stool",
    "TVStand": "tv stand",
    "TableTopDecor": "tabletop decor",
    "TeddyBear": "teddy bear",
    "Television": "television",
    "TennisRacket": "tennis racket",
    "TissueBox": "tissue box",
    "Toaster": "toaster",
    "Toilet": "toilet",
    "ToiletPaper": "toilet paper",
    "ToiletPaperHanger": "toilet paper hanger",
    "Tomato": "tomato",
    "Towel": "towel",
    "TowelHolder": "towel holder",
    "VacuumCleaner": "vacuum cleaner",
    "Vase": "vase",
    "WashingMachine": "washing machine",
    "Watch": "watch",
    "WateringCan": "watering can",
    "Window": "window",
    "WineBottle": "wine bottle",
}
"""ProcTHOR object type -> plain-words label (all 109 types of ai2thor_object_footprints.csv)."""

NOT_OBJECTS = frozenset({"Doorframe", "Doorway", "Window", "Blinds", "LightSwitch"})
"""Types that are part of the building, not objects a detector reports."""

TARGET_TYPES: tuple[str, ...] = ("Bed", "Chair", "HousePlant", "Sofa", "Television", "Toilet")
"""The default target vocabulary: the HM3D ObjectNav categories (bed, chair, plant, sofa, tv,
toilet) as ProcTHOR types."""

TARGET_GROUPS: dict[str, tuple[str, ...]] = {
    "room_specific": ("Bed", "Toilet", "Sofa"),
    "exploration": ("Television", "Chair", "HousePlant"),
}
"""Issue 32's split of the HM3D targets: bed (100 % in bedrooms), toilet (100 % in bathrooms)
and sofa (82 % in living rooms) carry room knowledge; TV (49 % in living rooms), chair (36 %)
and plant (35 %) are mostly found by exploring (measured over 32 houses). Here, not in the
simulator, because the evaluator's report reads it in every mode."""

_TYPE_OF: dict[str, str] = {label: t for t, label in LABELS.items()}


def label_of(object_type: str) -> str:
    """Plain-words label of a ProcTHOR object type ("HousePlant" -> "house plant")."""
    label = LABELS.get(object_type)
    if label is None:
        label = " ".join(w.lower() for w in re.findall(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|\d+", object_type))
    return label or object_type.lower()


def type_of(label: str) -> str | None:
    """The ProcTHOR object type of a plain-words label, or None when it is not in the table."""
    return _TYPE_OF.get(label.strip().lower())


def target_group(target: str) -> str:
    """`room_specific` or `exploration` (TARGET_GROUPS) for a type or its label; `other` otherwise."""
    object_type = target if target in LABELS else (type_of(target) or target)
    return next((name for name, types in TARGET_GROUPS.items() if object_type in types), "other")

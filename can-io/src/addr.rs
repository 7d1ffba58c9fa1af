//! Who is on the bus: the four hydraulic axes, the nodes, and their
//! configurable J1939 source addresses.

/// A hydraulic axis of the excavator, each driven by one valve controller.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Axis {
    /// Upper-carriage swing: a hydraulic rotary motor, so positions are
    /// joint angles (rad) and feed-forward is a torque (N·m).
    Swing,
    /// Boom cylinder: positions are cylinder strokes (m), feed-forward a force (N).
    Boom,
    /// Stick (arm) cylinder: stroke (m), force (N).
    Stick,
    /// Bucket cylinder: stroke (m), force (N).
    Bucket,
}

impl Axis {
    /// All axes, in wire index order.
    pub const ALL: [Axis; 4] = [Axis::Swing, Axis::Boom, Axis::Stick, Axis::Bucket];

    /// 0..=3, used in data IDs and address tables.
    pub const fn index(self) -> usize {
        match self {
            Axis::Swing => 0,
            Axis::Boom => 1,
            Axis::Stick => 2,
            Axis::Bucket => 3,
        }
    }

    /// Inverse of [`Axis::index`].
    pub const fn from_index(i: usize) -> Option<Axis> {
        match i {
            0 => Some(Axis::Swing),
            1 => Some(Axis::Boom),
            2 => Some(Axis::Stick),
            3 => Some(Axis::Bucket),
            _ => None,
        }
    }

    /// Swing is rotary; the other three are linear cylinders. This decides
    /// the unit and scaling of the position, velocity and feed-forward signals.
    pub const fn is_rotary(self) -> bool {
        matches!(self, Axis::Swing)
    }

    /// Name used in DBC message and node names.
    pub const fn name(self) -> &'static str {
        match self {
            Axis::Swing => "Swing",
            Axis::Boom => "Boom",
            Axis::Stick => "Stick",
            Axis::Bucket => "Bucket",
        }
    }
}

/// A node on the bus: the onboard runtime or one axis' valve controller (ECU).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Node {
    /// The onboard planning/control runtime (the bus master).
    Runtime,
    /// The valve controller of an axis.
    Ecu(Axis),
}

impl Node {
    /// All nodes: the runtime first, then the ECUs in axis order.
    pub const ALL: [Node; 5] = [
        Node::Runtime,
        Node::Ecu(Axis::Swing),
        Node::Ecu(Axis::Boom),
        Node::Ecu(Axis::Stick),
        Node::Ecu(Axis::Bucket),
    ];

    /// DBC node name (`BU_`).
    pub const fn dbc_name(self) -> &'static str {
        match self {
            Node::Runtime => "Runtime",
            Node::Ecu(Axis::Swing) => "EcuSwing",
            Node::Ecu(Axis::Boom) => "EcuBoom",
            Node::Ecu(Axis::Stick) => "EcuStick",
            Node::Ecu(Axis::Bucket) => "EcuBucket",
        }
    }

    /// Short name used as a DBC message-name suffix.
    pub const fn name(self) -> &'static str {
        match self {
            Node::Runtime => "Runtime",
            Node::Ecu(a) => a.name(),
        }
    }
}

/// Why an [`Addresses`] set was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AddressError {
    /// 0xFE (J1939 "null address") and 0xFF (global) cannot be a node's source address.
    Reserved {
        /// The node given the reserved address.
        node: Node,
        /// The offending address.
        address: u8,
    },
    /// Two nodes were given the same source address.
    Duplicate {
        /// First node.
        a: Node,
        /// Second node.
        b: Node,
        /// The shared address.
        address: u8,
    },
}

impl core::fmt::Display for AddressError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            AddressError::Reserved { node, address } => {
                write!(
                    f,
                    "{node:?}: source address 0x{address:02X} is reserved (0xFE/0xFF)"
                )
            }
            AddressError::Duplicate { a, b, address } => {
                write!(f, "{a:?} and {b:?} share source address 0x{address:02X}")
            }
        }
    }
}

/// J1939 source addresses of the five nodes. Validated on construction:
/// distinct and not 0xFE/0xFF, so decoding can map an address back to
/// exactly one node.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Addresses {
    runtime: u8,
    ecus: [u8; 4],
}

impl Default for Addresses {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl Addresses {
    /// The addresses `config/excavator.dbc` is written for: runtime 0x10,
    /// ECUs swing 0x21, boom 0x22, stick 0x23, bucket 0x24.
    pub const DEFAULT: Addresses = Addresses {
        runtime: 0x10,
        ecus: [0x21, 0x22, 0x23, 0x24],
    };

    /// Validates and builds an address set. `ecus` is indexed by [`Axis::index`].
    pub fn new(runtime: u8, ecus: [u8; 4]) -> Result<Self, AddressError> {
        let a = Addresses { runtime, ecus };
        for (i, n) in Node::ALL.iter().enumerate() {
            let addr = a.of(*n);
            if addr >= 0xFE {
                return Err(AddressError::Reserved {
                    node: *n,
                    address: addr,
                });
            }
            for m in &Node::ALL[i + 1..] {
                if a.of(*m) == addr {
                    return Err(AddressError::Duplicate {
                        a: *n,
                        b: *m,
                        address: addr,
                    });
                }
            }
        }
        Ok(a)
    }

    /// Source address of the runtime.
    pub const fn runtime(&self) -> u8 {
        self.runtime
    }

    /// Source address of an axis' valve controller.
    pub const fn ecu(&self, axis: Axis) -> u8 {
        self.ecus[axis.index()]
    }

    /// Source address of any node.
    pub const fn of(&self, node: Node) -> u8 {
        match node {
            Node::Runtime => self.runtime,
            Node::Ecu(a) => self.ecu(a),
        }
    }

    /// The node owning a source address, if any.
    pub fn node_at(&self, address: u8) -> Option<Node> {
        Node::ALL.into_iter().find(|n| self.of(*n) == address)
    }

    /// The axis whose ECU owns `address`, if any.
    pub fn axis_at(&self, address: u8) -> Option<Axis> {
        match self.node_at(address) {
            Some(Node::Ecu(a)) => Some(a),
            _ => None,
        }
    }
}

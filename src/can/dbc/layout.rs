//! Where a signal's bits sit in a frame: Intel and Motorola byte order (Motorola with the DBC
//! start-bit convention), sizes of 1–64 bits, the spans of bytes they cover.

/// Byte order of a signal: `@1` Intel (little endian), `@0` Motorola (big endian).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ByteOrder {
    Intel,
    Motorola,
}

/// How the raw bits are read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ValueKind {
    /// Two's complement or unsigned integer (see [`SignalDef::signed`]).
    Integer,
    /// IEEE 754 single (`SIG_VALTYPE_ ... 1`), 32 bits.
    F32,
    /// IEEE 754 double (`SIG_VALTYPE_ ... 2`), 64 bits.
    F64,
}

/// Where a signal's bits are in the payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct BitLayout {
    /// DBC start bit: the least significant bit for Intel, the most significant for Motorola.
    pub start: u16,
    /// 1–64.
    pub size: u8,
    pub order: ByteOrder,
}

/// Payload bytes a layout touches and the shift of its LSB inside them.
struct Span {
    first: usize,
    n: usize,
    shift: u32,
}

impl BitLayout {
    fn span(&self) -> Option<Span> {
        let (start, size) = (self.start as usize, self.size as usize);
        if size == 0 || size > 64 {
            return None;
        }
        match self.order {
            ByteOrder::Intel => {
                let first = start / 8;
                let last = (start + size - 1) / 8;
                Some(Span {
                    first,
                    n: last - first + 1,
                    shift: (start % 8) as u32,
                })
            }
            ByteOrder::Motorola => {
                // Linear big-endian numbering: position 0 is the MSB of byte 0.
                let msb = (start / 8) * 8 + 7 - start % 8;
                let lsb = msb + size - 1;
                let (first, last) = (msb / 8, lsb / 8);
                let n = last - first + 1;
                Some(Span {
                    first,
                    n,
                    shift: (n * 8 - 1 - (lsb - first * 8)) as u32,
                })
            }
        }
    }

    /// Number of payload bytes the signal needs (its last byte + 1), `None` for a bad size.
    pub fn bytes_needed(&self) -> Option<usize> {
        self.span().map(|s| s.first + s.n)
    }

    /// True when the signal lies inside a payload of `len` bytes.
    pub fn fits(&self, len: usize) -> bool {
        self.bytes_needed().is_some_and(|n| n <= len)
    }

    fn mask(&self) -> u128 {
        (1u128 << self.size) - 1
    }

    fn load(&self, s: &Span, data: &[u8]) -> u128 {
        let bytes = &data[s.first..s.first + s.n];
        match self.order {
            ByteOrder::Intel => bytes
                .iter()
                .rev()
                .fold(0u128, |acc, b| (acc << 8) | *b as u128),
            ByteOrder::Motorola => bytes.iter().fold(0u128, |acc, b| (acc << 8) | *b as u128),
        }
    }

    fn store(&self, s: &Span, data: &mut [u8], chunk: u128) {
        let bytes = &mut data[s.first..s.first + s.n];
        let n = bytes.len();
        for (i, b) in bytes.iter_mut().enumerate() {
            let k = match self.order {
                ByteOrder::Intel => i,
                ByteOrder::Motorola => n - 1 - i,
            };
            *b = (chunk >> (8 * k)) as u8;
        }
    }

    /// The raw bits (right-aligned, not sign-extended), `None` if the signal does not fit.
    pub fn extract(&self, data: &[u8]) -> Option<u64> {
        let s = self.span()?;
        if s.first + s.n > data.len() {
            return None;
        }
        Some(((self.load(&s, data) >> s.shift) & self.mask()) as u64)
    }

    /// Write the low `size` bits of `raw`, leaving the other bits of the payload alone.
    pub fn insert(&self, data: &mut [u8], raw: u64) -> Option<()> {
        let s = self.span()?;
        if s.first + s.n > data.len() {
            return None;
        }
        let mask = self.mask() << s.shift;
        let chunk = (self.load(&s, data) & !mask) | (((raw as u128) << s.shift) & mask);
        self.store(&s, data, chunk);
        Some(())
    }
}

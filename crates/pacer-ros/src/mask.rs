//! [`MaskSlot`]: the validity mask in force and the rule for replacing it.
//!
//! A mask belongs to the frames of its size. A mask of another size than the frames coming in
//! (or, before any frame, than the mask in force) is refused with the reason and the old mask
//! stays: replacing it would send the frames out unmasked. A frame whose size differs from the
//! mask in force is still costed, unmasked, and the caller is told so that it can warn.

use std::cell::Cell;

/// A mask and its size.
#[derive(Debug, Clone)]
struct Mask {
    size: (u32, u32),
    valid: Vec<bool>,
}

/// The mask in force and the size of the last frame seen.
#[derive(Debug, Default)]
pub struct MaskSlot {
    mask: Option<Mask>,
    // Frames are costed through `&self`; the last size seen is bookkeeping, not state of the
    // costmap.
    frame_size: Cell<Option<(u32, u32)>>,
}

/// What applies to one frame.
#[derive(Debug, PartialEq)]
pub enum MaskFor<'a> {
    /// No mask in force: every pixel valid.
    None,
    /// The mask in force, of the frame's size.
    Mask(&'a [bool]),
    /// A mask is in force but of another size: the frame goes out unmasked, for this reason.
    Mismatch(String),
}

impl MaskSlot {
    /// Puts a `width x height` mask in force, unless its size differs from the frames' (or,
    /// before any frame, from the mask in force): then the old mask stays and the reason comes
    /// back.
    pub fn offer(&mut self, width: u32, height: u32, valid: Vec<bool>) -> Result<(), String> {
        let size = (width, height);
        let expected = self
            .frame_size
            .get()
            .map(|s| (s, "the frames"))
            .or_else(|| self.mask.as_ref().map(|m| (m.size, "the mask in force")));
        if let Some((want, whose)) = expected {
            if want != size {
                return Err(format!(
                    "the mask is {width} x {height} (width x height), but {whose} {} {} x {}; \
                     the old mask stays",
                    if whose == "the frames" { "are" } else { "is" },
                    want.0,
                    want.1
                ));
            }
        }
        self.mask = Some(Mask { size, valid });
        Ok(())
    }

    /// The mask for a `width x height` frame; remembers the frame's size for [`Self::offer`].
    pub fn for_frame(&self, width: u32, height: u32) -> MaskFor<'_> {
        self.frame_size.set(Some((width, height)));
        match &self.mask {
            None => MaskFor::None,
            Some(m) if m.size == (width, height) => MaskFor::Mask(&m.valid),
            Some(m) => MaskFor::Mismatch(format!(
                "the frame is {width} x {height} but the mask in force is {} x {} (width x \
                 height): costed unmasked",
                m.size.0, m.size.1
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mask_of_another_size_is_refused_and_the_old_one_stays() {
        let mut slot = MaskSlot::default();
        assert_eq!(slot.for_frame(4, 2), MaskFor::None);
        let e = slot.offer(2, 1, vec![true; 2]).unwrap_err();
        assert!(e.contains("2 x 1") && e.contains("frames are 4 x 2"), "{e}");
        let m: Vec<bool> = (0..8).map(|i| i % 2 == 0).collect();
        slot.offer(4, 2, m.clone()).unwrap();
        assert_eq!(slot.for_frame(4, 2), MaskFor::Mask(&m));
        assert!(slot.offer(8, 4, vec![true; 32]).is_err());
        assert_eq!(
            slot.for_frame(4, 2),
            MaskFor::Mask(&m),
            "the old mask stays"
        );
        // Frames of another size go out unmasked, and the caller hears why.
        match slot.for_frame(8, 4) {
            MaskFor::Mismatch(why) => assert!(why.contains("8 x 4") && why.contains("4 x 2")),
            other => panic!("{other:?}"),
        }
        // Before any frame, the mask in force sets the size.
        let mut fresh = MaskSlot::default();
        fresh.offer(4, 2, m.clone()).unwrap();
        let e = fresh.offer(2, 2, vec![true; 4]).unwrap_err();
        assert!(e.contains("mask in force is 4 x 2"), "{e}");
    }
}

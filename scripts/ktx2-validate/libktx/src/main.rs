// Validates KTX2 files with Khronos libktx (v4.0.0 via libktx-rs-sys): load, header fields, and
// every level/face image compared byte for byte with the file's level data at libktx's offsets.
use libktx_rs_sys::*;
fn main() {
    let mut bad = 0;
    for p in std::env::args().skip(1) {
        let b = std::fs::read(&p).unwrap();
        let mut t: *mut ktxTexture2 = std::ptr::null_mut();
        let rc = unsafe { ktxTexture2_CreateFromMemory(b.as_ptr(), b.len() as _, ktxTextureCreateFlagBits_KTX_TEXTURE_CREATE_LOAD_IMAGE_DATA_BIT as _, &mut t) };
        if rc != 0 { println!("{p}: libktx error {rc}"); bad += 1; continue; }
        let tx = unsafe { &*t };
        let mut ok = true;
        for lvl in 0..tx.numLevels {
            for f in 0..tx.numFaces {
                let mut off: ktx_size_t = 0;
                let rc = unsafe { ((*tx.vtbl).GetImageOffset.unwrap())(t as *mut ktxTexture, lvl, 0, f, &mut off) };
                let n = ((tx.baseWidth >> lvl).max(1)) as usize;
                let texel = match tx.vkFormat { 109 => 16, 97 => 8, 122 => 4, v => { println!("{p}: vkFormat {v} unknown to this check"); ok = false; 0 } };
                let sz = n * n * texel;
                let lib = unsafe { std::slice::from_raw_parts(tx.pData.add(off as usize), sz) };
                let lo = u64::from_le_bytes(b[80 + 24 * lvl as usize..88 + 24 * lvl as usize].try_into().unwrap()) as usize;
                let file = &b[lo + f as usize * sz..lo + (f as usize + 1) * sz];
                if rc != 0 || lib != file { ok = false; }
            }
        }
        println!("{p}: libktx loaded ok: vkFormat {} {}² cubemap {} faces {} levels {}, images match file: {ok}", tx.vkFormat, tx.baseWidth, tx.isCubemap, tx.numFaces, tx.numLevels);
        if !ok { bad += 1; }
        unsafe { ((*tx.vtbl).Destroy.unwrap())(t as *mut ktxTexture) };
    }
    std::process::exit(bad);
}

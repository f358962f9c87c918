pairs:
  - preferred: {image: p/b.png, crop: [4294967295, 4294967295, 4294967295, 4294967295]}
    other: {file: p/a.png}

controller:
  park: {enabled: true}

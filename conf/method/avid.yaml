name: avid

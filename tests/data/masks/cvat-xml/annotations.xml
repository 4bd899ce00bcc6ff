<?xml version="1.0" encoding="utf-8"?>
<annotations>
  <version>1.1</version>
  <meta>
    <task>
      <name>arms</name>
      <labels>
        <label><name>arm</name><type>any</type></label>
        <label><name>phone</name><type>any</type></label>
      </labels>
    </task>
  </meta>
  <image id="0" name="img_a.jpg" width="40" height="30">
    <polygon label="arm" source="manual" occluded="0" points="10.00,5.00;25.00,5.00;25.00,15.00;10.00,15.00" z_order="0">
    </polygon>
    <polygon label="phone" source="manual" occluded="0" points="0.00,0.00;2.00,0.00;2.00,2.00" z_order="0">
    </polygon>
  </image>
  <image id="1" name="img_b.jpg" width="40" height="30">
    <mask label="arm" source="manual" occluded="0" rle="0, 3, 1, 2, 2, 1, 3" left="2" top="20" width="3" height="4" z_order="0">
    </mask>
    <mask label="arm" source="manual" occluded="0" rle="4, 2" left="30" top="0" width="3" height="2" z_order="0">
    </mask>
  </image>
  <image id="2" name="img_empty.jpg" width="40" height="30">
  </image>
</annotations>

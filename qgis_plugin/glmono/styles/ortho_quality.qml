<!DOCTYPE qgis PUBLIC 'http://mrcc.com/qgis.dtd' 'SYSTEM'>
<qgis hasScaleBasedVisibilityFlag="0" version="3.22.16-Białowieża" maxScale="0" minScale="1e+08" styleCategories="AllStyleCategories">
  <flags>
    <Identifiable>1</Identifiable>
    <Removable>1</Removable>
    <Searchable>1</Searchable>
    <Private>0</Private>
  </flags>
  <temporal fetchMode="0" mode="0" enabled="0">
    <fixedRange>
      <start></start>
      <end></end>
    </fixedRange>
  </temporal>
  <customproperties>
    <Option type="Map">
      <Option type="QString" name="identify/format" value="Value"/>
    </Option>
  </customproperties>
  <pipe-data-defined-properties>
    <Option type="Map">
      <Option type="QString" name="name" value=""/>
      <Option name="properties"/>
      <Option type="QString" name="type" value="collection"/>
    </Option>
  </pipe-data-defined-properties>
  <pipe>
    <provider>
      <resampling zoomedInResamplingMethod="nearestNeighbour" maxOversampling="2" enabled="false" zoomedOutResamplingMethod="nearestNeighbour"/>
    </provider>
    <rasterrenderer type="singlebandpseudocolor" alphaBand="-1" nodataColor="" band="3" classificationMax="10" classificationMin="0" opacity="1">
      <minMaxOrigin>
        <limits>None</limits>
        <extent>WholeRaster</extent>
        <statAccuracy>Estimated</statAccuracy>
        <cumulativeCutLower>0.02</cumulativeCutLower>
        <cumulativeCutUpper>0.98</cumulativeCutUpper>
        <stdDevFactor>2</stdDevFactor>
      </minMaxOrigin>
      <rastershader>
        <colorrampshader minimumValue="0" labelPrecision="2" clip="0" colorRampType="INTERPOLATED" maximumValue="10" classificationMode="1">
          <colorramp type="gradient" name="[source]">
            <Option type="Map">
              <Option type="QString" name="color1" value="0,0,4,255"/>
              <Option type="QString" name="color2" value="252,253,191,255"/>
              <Option type="QString" name="discrete" value="0"/>
              <Option type="QString" name="rampType" value="gradient"/>
              <Option type="QString" name="stops" value="0.0196078;2,2,11,255:0.0392157;5,4,22,255:0.0588235;9,7,32,255:0.0784314;14,11,43,255:0.0980392;20,14,54,255:0.117647;26,16,66,255:0.137255;33,17,78,255:0.156863;41,17,90,255:0.176471;49,17,101,255:0.196078;57,15,110,255:0.215686;66,15,117,255:0.235294;74,16,121,255:0.254902;82,19,124,255:0.27451;90,22,126,255:0.294118;98,25,128,255:0.313725;106,28,129,255:0.333333;114,31,129,255:0.352941;121,34,130,255:0.372549;129,37,129,255:0.392157;137,40,129,255:0.411765;145,43,129,255:0.431373;153,45,128,255:0.45098;161,48,126,255:0.470588;170,51,125,255:0.490196;178,53,123,255:0.509804;186,56,120,255:0.529412;194,59,117,255:0.54902;202,62,114,255:0.568627;210,66,111,255:0.588235;217,70,107,255:0.607843;224,76,103,255:0.627451;231,82,99,255:0.647059;236,88,96,255:0.666667;241,96,93,255:0.686275;244,105,92,255:0.705882;247,114,92,255:0.72549;249,123,93,255:0.745098;251,133,96,255:0.764706;252,142,100,255:0.784314;253,152,105,255:0.803922;254,161,110,255:0.823529;254,170,116,255:0.843137;254,180,123,255:0.862745;254,189,130,255:0.882353;254,198,138,255:0.901961;254,207,146,255:0.921569;254,216,154,255:0.941176;253,226,163,255:0.960784;253,235,172,255:0.980392;252,244,182,255"/>
            </Option>
            <prop v="0,0,4,255" k="color1"/>
            <prop v="252,253,191,255" k="color2"/>
            <prop v="0" k="discrete"/>
            <prop v="gradient" k="rampType"/>
            <prop v="0.0196078;2,2,11,255:0.0392157;5,4,22,255:0.0588235;9,7,32,255:0.0784314;14,11,43,255:0.0980392;20,14,54,255:0.117647;26,16,66,255:0.137255;33,17,78,255:0.156863;41,17,90,255:0.176471;49,17,101,255:0.196078;57,15,110,255:0.215686;66,15,117,255:0.235294;74,16,121,255:0.254902;82,19,124,255:0.27451;90,22,126,255:0.294118;98,25,128,255:0.313725;106,28,129,255:0.333333;114,31,129,255:0.352941;121,34,130,255:0.372549;129,37,129,255:0.392157;137,40,129,255:0.411765;145,43,129,255:0.431373;153,45,128,255:0.45098;161,48,126,255:0.470588;170,51,125,255:0.490196;178,53,123,255:0.509804;186,56,120,255:0.529412;194,59,117,255:0.54902;202,62,114,255:0.568627;210,66,111,255:0.588235;217,70,107,255:0.607843;224,76,103,255:0.627451;231,82,99,255:0.647059;236,88,96,255:0.666667;241,96,93,255:0.686275;244,105,92,255:0.705882;247,114,92,255:0.72549;249,123,93,255:0.745098;251,133,96,255:0.764706;252,142,100,255:0.784314;253,152,105,255:0.803922;254,161,110,255:0.823529;254,170,116,255:0.843137;254,180,123,255:0.862745;254,189,130,255:0.882353;254,198,138,255:0.901961;254,207,146,255:0.921569;254,216,154,255:0.941176;253,226,163,255:0.960784;253,235,172,255:0.980392;252,244,182,255" k="stops"/>
          </colorramp>
          <item value="0" alpha="255" label="0" color="#000004"/>
          <item value="0.196078" alpha="255" label="0.196" color="#02020b"/>
          <item value="0.392157" alpha="255" label="0.392" color="#050416"/>
          <item value="0.588235" alpha="255" label="0.588" color="#090720"/>
          <item value="0.784314" alpha="255" label="0.784" color="#0e0b2b"/>
          <item value="0.980392" alpha="255" label="0.98" color="#140e36"/>
          <item value="1.17647" alpha="255" label="1.18" color="#1a1042"/>
          <item value="1.37255" alpha="255" label="1.37" color="#21114e"/>
          <item value="1.56863" alpha="255" label="1.57" color="#29115a"/>
          <item value="1.76471" alpha="255" label="1.76" color="#311165"/>
          <item value="1.96078" alpha="255" label="1.96" color="#390f6e"/>
          <item value="2.15686" alpha="255" label="2.16" color="#420f75"/>
          <item value="2.35294" alpha="255" label="2.35" color="#4a1079"/>
          <item value="2.54902" alpha="255" label="2.55" color="#52137c"/>
          <item value="2.7451" alpha="255" label="2.75" color="#5a167e"/>
          <item value="2.94118" alpha="255" label="2.94" color="#621980"/>
          <item value="3.13725" alpha="255" label="3.14" color="#6a1c81"/>
          <item value="3.33333" alpha="255" label="3.33" color="#721f81"/>
          <item value="3.52941" alpha="255" label="3.53" color="#792282"/>
          <item value="3.72549" alpha="255" label="3.73" color="#812581"/>
          <item value="3.92157" alpha="255" label="3.92" color="#892881"/>
          <item value="4.11765" alpha="255" label="4.12" color="#912b81"/>
          <item value="4.31373" alpha="255" label="4.31" color="#992d80"/>
          <item value="4.5098" alpha="255" label="4.51" color="#a1307e"/>
          <item value="4.705880000000001" alpha="255" label="4.71" color="#aa337d"/>
          <item value="4.90196" alpha="255" label="4.9" color="#b2357b"/>
          <item value="5.09804" alpha="255" label="5.1" color="#ba3878"/>
          <item value="5.29412" alpha="255" label="5.29" color="#c23b75"/>
          <item value="5.4902" alpha="255" label="5.49" color="#ca3e72"/>
          <item value="5.68627" alpha="255" label="5.69" color="#d2426f"/>
          <item value="5.88235" alpha="255" label="5.88" color="#d9466b"/>
          <item value="6.07843" alpha="255" label="6.08" color="#e04c67"/>
          <item value="6.27451" alpha="255" label="6.27" color="#e75263"/>
          <item value="6.470590000000001" alpha="255" label="6.47" color="#ec5860"/>
          <item value="6.66667" alpha="255" label="6.67" color="#f1605d"/>
          <item value="6.86275" alpha="255" label="6.86" color="#f4695c"/>
          <item value="7.05882" alpha="255" label="7.06" color="#f7725c"/>
          <item value="7.2549" alpha="255" label="7.25" color="#f97b5d"/>
          <item value="7.45098" alpha="255" label="7.45" color="#fb8560"/>
          <item value="7.64706" alpha="255" label="7.65" color="#fc8e64"/>
          <item value="7.84314" alpha="255" label="7.84" color="#fd9869"/>
          <item value="8.03922" alpha="255" label="8.04" color="#fea16e"/>
          <item value="8.235289999999999" alpha="255" label="8.24" color="#feaa74"/>
          <item value="8.431370000000001" alpha="255" label="8.43" color="#feb47b"/>
          <item value="8.62745" alpha="255" label="8.63" color="#febd82"/>
          <item value="8.82353" alpha="255" label="8.82" color="#fec68a"/>
          <item value="9.01961" alpha="255" label="9.02" color="#fecf92"/>
          <item value="9.21569" alpha="255" label="9.22" color="#fed89a"/>
          <item value="9.411760000000001" alpha="255" label="9.41" color="#fde2a3"/>
          <item value="9.60784" alpha="255" label="9.61" color="#fdebac"/>
          <item value="9.80392" alpha="255" label="9.8" color="#fcf4b6"/>
          <item value="10" alpha="255" label="10" color="#fcfdbf"/>
          <rampLegendSettings useContinuousLegend="1" suffix=" m" minimumLabel="" direction="0" maximumLabel="" orientation="2" prefix="">
            <numericFormat id="basic">
              <Option type="Map">
                <Option type="QChar" name="decimal_separator" value=""/>
                <Option type="int" name="decimals" value="2"/>
                <Option type="int" name="rounding_type" value="0"/>
                <Option type="bool" name="show_plus" value="false"/>
                <Option type="bool" name="show_thousand_separator" value="true"/>
                <Option type="bool" name="show_trailing_zeros" value="false"/>
                <Option type="QChar" name="thousand_separator" value=""/>
              </Option>
            </numericFormat>
          </rampLegendSettings>
        </colorrampshader>
      </rastershader>
    </rasterrenderer>
    <brightnesscontrast brightness="0" gamma="1" contrast="0"/>
    <huesaturation colorizeStrength="100" grayscaleMode="0" colorizeRed="255" saturation="0" colorizeOn="0" invertColors="0" colorizeGreen="128" colorizeBlue="128"/>
    <rasterresampler maxOversampling="2"/>
    <resamplingStage>resamplingFilter</resamplingStage>
  </pipe>
  <blendMode>0</blendMode>
</qgis>
